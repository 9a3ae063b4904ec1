"""Feature normalisation from dataset statistics, as a serialisable torch module.

Owns the affine maps between raw robot units and the range the model sees. Knows nothing of how
the statistics were computed or of the model that uses it; the policy keeps one inside its
checkpoint so that a trained run carries the normalisation it was trained with.
"""

from typing import Any

import torch
from torch import nn

from selvla.core.errors import InvalidValueError, check_name

MODES = ("mean_std", "quantile", "min_max", "identity")
"""mean_std: (x - mean) / std. quantile: [q01, q99] → [-1, 1] (openpi's choice for actions, robust
to outliers). min_max: [min, max] → [-1, 1]. identity: unchanged."""

EPS = 1e-6


def _buffer_name(key: str) -> str:
    # Buffer names may not contain dots; feature names do ("observation.state").
    return key.replace(".", "__")


def _loc_scale(mode: str, stats: dict[str, Any], key: str) -> tuple[torch.Tensor, torch.Tensor]:
    needed = {"mean_std": ("mean", "std"), "quantile": ("q01", "q99"), "min_max": ("min", "max")}
    missing = [s for s in needed.get(mode, ()) if s not in stats]
    if missing:
        raise InvalidValueError(f"stats of {key!r} lack {missing} needed by mode {mode!r}")
    if mode == "identity":
        shape = torch.as_tensor(stats.get("mean", stats.get("min", [0.0]))).shape
        return torch.zeros(shape), torch.ones(shape)
    low, high = (torch.as_tensor(stats[s], dtype=torch.float32) for s in needed[mode])
    if mode == "mean_std":
        return low, high.clamp_min(EPS)
    return (low + high) / 2, ((high - low) / 2).clamp_min(EPS)


class Normalizer(nn.Module):
    """Per-feature affine normalisation: `normalize(x) = (x - loc) / scale`.

    Build it with `from_stats`; rebuild a saved one with `from_config(cfg)` followed by
    `load_state_dict(state)`. Tensors of shape [..., F] are normalised along their last dim F.
    """

    def __init__(self, modes: dict[str, str], shapes: dict[str, tuple[int, ...]]) -> None:
        super().__init__()
        for mode in modes.values():
            check_name("normalisation mode", mode, MODES)
        if set(modes) != set(shapes):
            raise InvalidValueError(f"modes {sorted(modes)} and shapes {sorted(shapes)} differ")
        self.modes = dict(modes)
        self.shapes = {key: tuple(shape) for key, shape in shapes.items()}
        for key, shape in self.shapes.items():
            self.register_buffer(f"{_buffer_name(key)}_loc", torch.zeros(shape))
            self.register_buffer(f"{_buffer_name(key)}_scale", torch.ones(shape))

    @classmethod
    def from_stats(cls, stats: dict[str, dict[str, Any]], modes: dict[str, str]) -> "Normalizer":
        """stats: LeRobot `meta/stats.json` content (feature → {"mean", "std", "q01", ...})."""
        for mode in modes.values():
            check_name("normalisation mode", mode, MODES)
        locs_scales = {}
        for key, mode in modes.items():
            check_name("feature with stats", key, stats)
            locs_scales[key] = _loc_scale(mode, stats[key], key)
        normalizer = cls(modes, {key: tuple(loc.shape) for key, (loc, _) in locs_scales.items()})
        for key, (loc, scale) in locs_scales.items():
            normalizer.get_buffer(f"{_buffer_name(key)}_loc").copy_(loc)
            normalizer.get_buffer(f"{_buffer_name(key)}_scale").copy_(scale)
        return normalizer

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "Normalizer":
        return cls(config["modes"], {k: tuple(v) for k, v in config["shapes"].items()})

    def config(self) -> dict[str, Any]:
        """JSON-able description; the values themselves live in `state_dict()`."""
        return {"modes": dict(self.modes), "shapes": {k: list(v) for k, v in self.shapes.items()}}

    def _loc_scale(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        check_name("normalised feature", key, self.modes)
        return (
            self.get_buffer(f"{_buffer_name(key)}_loc"),
            self.get_buffer(f"{_buffer_name(key)}_scale"),
        )

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """x: [..., F] raw → [..., F] normalised."""
        loc, scale = self._loc_scale(key)
        return (x - loc) / scale

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """x: [..., F] normalised → [..., F] raw."""
        loc, scale = self._loc_scale(key)
        return x * scale + loc
