"""The DIGIT-like tactile sensor on the left finger: gel indentation from a depth render, shaded.

An orthographic depth camera sits inside the left finger, behind its rigid pad (whose geoms the
render hides), and looks across the jaw. Whatever lies within `gel_mm` of the pad surface presses
into a virtual elastomer; the indentation field is shaded by three coloured lights over a static
background, like a GelSight/DIGIT image. A wire pressed through the whole gel would leave a band
as wide as its diameter (the thick wire's 2 pixels wider at 64×64); a wire held in the grasp
indents the gel only 0.35 mm, so its band is a chord of it: 8 rows for the thin wire, 9 for the
thick one (`selvla bench sim --parts imprint`, `results/sim_imprint.json`). Where on the finger
that band lies depends on how deep in the jaw the wire is held; the image shows it moved to its
middle row (`centred_on_contact`), as a driver tracking the contact patch would.

Knows nothing of tasks; it only needs the depth image and the camera geometry from `robot`.
"""

from dataclasses import dataclass

import numpy as np

from selvla.core.errors import InvalidValueError
from selvla.sim import robot


@dataclass(frozen=True)
class TactileConfig:
    """The tactile sensor's model.

    Attributes:
        gel_mm: elastomer thickness in mm; objects closer than this to the pad indent it.
        relief: how strongly surface slopes are shaded (unitless gain on the normal).
        noise: standard deviation of per-pixel noise in 8-bit levels.
        centre_contact: the image is shifted along the finger (its rows) so that the contact
            lies on the middle row (`centred_on_contact`), as a driver that tracks the contact
            patch would report it.
    """

    gel_mm: float = robot.TACTILE_GEL * 1e3
    relief: float = 0.9
    noise: float = 1.5
    centre_contact: bool = True

    def __post_init__(self) -> None:
        if self.gel_mm <= 0:
            raise InvalidValueError(f"tactile gel_mm must be > 0, got {self.gel_mm}")
        if self.relief < 0 or self.noise < 0:
            raise InvalidValueError(
                f"tactile relief and noise must be >= 0, got {self.relief}, {self.noise}"
            )


# Light directions (in the image plane, plus a z component) and colours, as on a DIGIT.
_LIGHTS = np.array([[1.0, 0.0, 0.6], [-0.5, 0.87, 0.6], [-0.5, -0.87, 0.6]])
_LIGHTS /= np.linalg.norm(_LIGHTS, axis=1, keepdims=True)
_LIGHT_RGB = np.array([[230.0, 40.0, 40.0], [40.0, 220.0, 60.0], [40.0, 60.0, 235.0]])


def background(height: int, width: int) -> np.ndarray:
    """float32[H, W, 3] static image of the untouched gel (a soft vignette of the three LEDs)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    u = (x + 0.5) / width - 0.5
    v = (y + 0.5) / height - 0.5
    radius = np.sqrt(u**2 + v**2)
    base = np.array([118.0, 128.0, 150.0], dtype=np.float32)
    image = base * (1.0 - 0.35 * radius[..., None])
    image[..., 0] += 22.0 * u
    image[..., 2] += 18.0 * v
    return image.astype(np.float32)


def centred_on_contact(press: np.ndarray) -> np.ndarray:
    """A gel indentation float32[H, W] shifted along its rows, zero-filled, so that the
    press-weighted mean row lies on the middle row (nearest whole row); as it is when nothing
    presses.

    A wire held across the finger presses a band whose row says how deep in the jaw it lies,
    which a learner's own grasps vary by millimetres; centred, only the band's shape is left.
    """
    total = float(press.sum())
    if total <= 0:
        return press
    rows = np.arange(len(press), dtype=np.float64)
    centre = float(rows @ press.sum(axis=1)) / total
    shift = int(np.floor((len(press) - 1) / 2 - centre + 0.5))
    out = np.zeros_like(press)
    if shift >= 0:
        out[shift:] = press[: len(press) - shift]
    else:
        out[:shift] = press[-shift:]
    return out


def pixel_mm(size: int) -> float:
    """Millimetres of pad per pixel of a `size`-pixel tactile image."""
    return robot.TACTILE_FIELD * 1e3 / size


class TactileSensor:
    """Turns a depth render of the pad camera into a shaded tactile image."""

    def __init__(self, config: TactileConfig = TactileConfig()) -> None:
        self.config = config
        self._background: dict[tuple[int, int], np.ndarray] = {}

    def indentation(self, depth: np.ndarray) -> np.ndarray:
        """float32[H, W] gel indentation in [0, 1] (1 = pressed through the whole gel) from an
        orthographic depth render float32[H, W] in m."""
        gel = self.config.gel_mm * 1e-3
        gap = depth - robot.TACTILE_BACKOFF
        return np.clip((gel - gap) / gel, 0.0, 1.0).astype(np.float32)

    def untouched(self, height: int, width: int, rng: np.random.Generator) -> np.ndarray:
        """The image when nothing is within the gel: background and noise, no render needed."""
        return self._finish(np.zeros((height, width), dtype=np.float32), rng)

    def shown(self, press: np.ndarray) -> np.ndarray:
        """The indentation float32[H, W] as the image shades it: centred on its contact when
        `centre_contact`, else as it is."""
        return centred_on_contact(press) if self.config.centre_contact else press

    def image(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Tactile image uint8[H, W, 3] from a depth render float32[H, W] (m)."""
        return self._finish(self.shown(self.indentation(depth)), rng)

    def _finish(self, press: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        height, width = press.shape
        if (height, width) not in self._background:
            self._background[height, width] = background(height, width)
        # Slopes in mm of indentation per mm of pad, so the shading does not depend on the
        # resolution.
        pixel = pixel_mm(height)
        height_mm = press * self.config.gel_mm
        gy, gx = np.gradient(height_mm, pixel)
        normal = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1) * [
            self.config.relief,
            self.config.relief,
            1.0,
        ]
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        flat = _LIGHTS[:, 2]  # shading of an untouched (flat) gel, subtracted below
        shade = normal @ _LIGHTS.T - flat  # [H, W, 3 lights]
        image = self._background[height, width] + shade @ _LIGHT_RGB
        # Pressed gel is thinner and lets more LED light through.
        image += 45.0 * press[..., None]
        if self.config.noise > 0:
            image += rng.normal(0.0, self.config.noise, image.shape)
        return np.clip(image, 0, 255).round().astype(np.uint8)
