"""The RGB cameras' imperfections: mount calibration error, vibration and pixel noise.

A rigidly mounted, noise-free camera turns a 0.2 mm shift of a finger or a wire edge into the
same flipped pixels in every episode, which any classifier reads; a real wrist camera is never
that repeatable. Each episode draws a small mount error for every RGB camera, each frame adds a
vibration jitter, and each image gets Gaussian sensor noise, all from the env's noise stream.

Owns only the perturbation of `data.cam_xpos`/`data.cam_xmat` just before a render (MuJoCo
recomputes them at the next step, so nothing accumulates) and the pixel noise. Knows nothing
of tasks.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from selvla.core.errors import InvalidValueError


@dataclass(frozen=True)
class RGBConfig:
    """Imperfections of an RGB camera.

    Attributes:
        mount_mm: standard deviation of the per-episode mount position error, mm per axis.
        mount_deg: standard deviation of the per-episode mount rotation error, degrees per axis.
        jitter_deg: standard deviation of the per-frame vibration, degrees per axis.
        noise: standard deviation of per-pixel Gaussian noise, 8-bit levels.
    """

    mount_mm: float = 1.5
    mount_deg: float = 1.2
    jitter_deg: float = 0.25
    noise: float = 2.5

    def __post_init__(self) -> None:
        for name in ("mount_mm", "mount_deg", "jitter_deg", "noise"):
            if getattr(self, name) < 0:
                raise InvalidValueError(f"rgb {name} must be >= 0, got {getattr(self, name)}")


def rotation(angles: np.ndarray) -> np.ndarray:
    """3×3 rotation of a rotation vector float64[3] (rad)."""
    quat = np.empty(4)
    angle = float(np.linalg.norm(angles))
    if angle < 1e-12:
        return np.eye(3)
    mujoco.mju_axisAngle2Quat(quat, angles / angle, angle)
    matrix = np.empty(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


class RGBCamera:
    """Per-episode mount error and per-frame jitter of one MuJoCo camera, plus pixel noise."""

    def __init__(self, model: mujoco.MjModel, camera: str, config: RGBConfig) -> None:
        self.id = model.camera(camera).id
        self.config = config
        self._mount_pos = np.zeros(3)
        self._mount_rot = np.eye(3)

    def new_episode(self, rng: np.random.Generator) -> None:
        self._mount_pos = rng.normal(0.0, self.config.mount_mm * 1e-3, 3)
        self._mount_rot = rotation(rng.normal(0.0, np.deg2rad(self.config.mount_deg), 3))

    def perturb(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Move the camera of `data` by its mount error and a fresh jitter (until next step)."""
        xmat = data.cam_xmat[self.id].reshape(3, 3)
        jitter = rotation(rng.normal(0.0, np.deg2rad(self.config.jitter_deg), 3))
        data.cam_xpos[self.id] = data.cam_xpos[self.id] + xmat @ self._mount_pos
        data.cam_xmat[self.id] = (xmat @ self._mount_rot @ jitter).reshape(9)

    def finish(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """uint8[H, W, 3] with sensor noise."""
        if self.config.noise <= 0:
            return image
        noisy = image + rng.normal(0.0, self.config.noise, image.shape)
        return np.clip(noisy, 0, 255).round().astype(np.uint8)
