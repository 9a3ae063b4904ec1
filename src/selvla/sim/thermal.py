"""The thermal camera: segmentation render → per-geom temperature → ambient window → colormap.

Owns the temperature image model (window, noise, blur, colormap). It sees only geom ids and a
temperature per geom, so a hot object looks exactly like a cold one in RGB: only this sensor
carries the difference. Knows nothing of tasks or which object is hot.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from selvla.core.errors import InvalidValueError

_GEOM_TYPE = int(mujoco.mjtObj.mjOBJ_GEOM)

AMBIENT_C = 24.0
"""Temperature of every geom a task does not heat, and of the background."""

# Anchors of an "ironbow" palette, cold → hot, as (position, RGB).
_PALETTE = np.array(
    [
        [0.00, 0, 0, 0],
        [0.20, 40, 0, 110],
        [0.45, 170, 20, 120],
        [0.65, 235, 90, 20],
        [0.85, 255, 200, 30],
        [1.00, 255, 255, 235],
    ],
    dtype=np.float64,
)


def colormap_lut() -> np.ndarray:
    """uint8[256, 3] lookup table of the palette."""
    x = np.linspace(0.0, 1.0, 256)
    channels = [np.interp(x, _PALETTE[:, 0], _PALETTE[:, 1 + c]) for c in range(3)]
    return np.stack(channels, axis=1).round().astype(np.uint8)


def box_blur(image: np.ndarray) -> np.ndarray:
    """3×3 box blur of a float32[H, W] image, edges replicated (the lens and sensor PSF)."""
    padded = np.pad(image, 1, mode="edge")
    rows = padded[:-2] + padded[1:-1] + padded[2:]
    return (rows[:, :-2] + rows[:, 1:-1] + rows[:, 2:]) / 9.0


@dataclass(frozen=True)
class ThermalConfig:
    """The thermal camera's model.

    Attributes:
        window_c: (low, high) °C mapped to the ends of the palette, a fixed ambient window as in
            the paper (IV-A) so that images of different episodes compare.
        noise_c: standard deviation of per-pixel Gaussian noise in °C (NETD).
    """

    window_c: tuple[float, float] = (15.0, 75.0)
    noise_c: float = 0.6

    def __post_init__(self) -> None:
        low, high = self.window_c
        if not high > low:
            raise InvalidValueError(f"thermal window_c must be (low, high), got {self.window_c}")
        if self.noise_c < 0:
            raise InvalidValueError(f"thermal noise_c must be >= 0, got {self.noise_c}")


class ThermalSensor:
    """Turns a segmentation render into a colorised thermal image."""

    def __init__(self, config: ThermalConfig = ThermalConfig()) -> None:
        self.config = config
        self._lut = colormap_lut()

    def image(
        self, segmentation: np.ndarray, geom_temperature: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Thermal image.

        Args:
            segmentation: int32[H, W, 2] from `mujoco.Renderer` segmentation mode (object id,
                object type); id -1 is background.
            geom_temperature: float64[ngeom] °C of every geom.
            rng: source of the sensor noise.
        Returns:
            uint8[H, W, 3] colorised image.
        """
        ids, types = segmentation[..., 0], segmentation[..., 1]
        # Geom pixels index the temperature table; the background (-1) and anything else is
        # ambient, the last entry.
        table = np.append(geom_temperature, AMBIENT_C)
        is_geom = (ids >= 0) & (types == _GEOM_TYPE)
        celsius = table[np.where(is_geom, ids, len(geom_temperature))].astype(np.float32)
        if self.config.noise_c > 0:
            celsius += rng.normal(0.0, self.config.noise_c, celsius.shape).astype(np.float32)
        celsius = box_blur(celsius)
        low, high = self.config.window_c
        level = np.clip((celsius - low) / (high - low), 0.0, 1.0)
        return self._lut[(level * 255).round().astype(np.intp)]
