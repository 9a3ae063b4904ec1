"""Feature normalisation from dataset statistics, as a serialisable torch module.

Owns the affine maps between raw robot units and the range the model sees, and the physical
resolution below which a feature's spread is not magnified (`SCALE_FLOORS`). Knows nothing of how
the statistics were computed or of the model that uses it; the policy keeps one inside its
checkpoint so that a trained run carries the normalisation it was trained with.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from selvla.core.constants import ACTION, OBS_STATE, STATE_DIM
from selvla.core.delta_actions import DELTA_ACTION
from selvla.core.errors import InvalidValueError, check_name

MODES = ("mean_std", "quantile", "min_max", "identity")
"""mean_std: (x - mean) / std. quantile: [q01, q99] → [-1, 1] (openpi's choice for actions, robust
to outliers). min_max: [min, max] → [-1, 1]. identity: unchanged."""

EPS = 1e-6
"""Numerical floor of every scale: a constant feature must not divide by zero."""

DEFAULT_MODES = {OBS_STATE: "mean_std", ACTION: "quantile"}
"""The policy's modes: mean/std for the state it reads, quantiles for the actions it generates."""

JOINT_FLOOR_RAD = 0.01
"""Smallest scale of a joint angle (state and target), in rad: about half a degree.

A joint that barely moves in the demonstrations (the forearm roll of a tool-down arm: std
~1e-3 rad, action half-range ~3e-5 rad, i.e. IK round-off) would otherwise be magnified
10^3-10^4 times: a policy's normalised state leaves the training range by tens of units at the
first contact, and the flow loss is spent on round-off. 0.01 rad moves the tool tip by at most
~6 mm on this arm (base yaw or shoulder at full reach, `selvla.sim.kinematics.tcp_position`),
below the centimetre the tasks tolerate and far above IK round-off; it is also ~6 counts of a
12-bit joint encoder, the resolution a real arm reports. Every joint that does move spreads
over tenths of a radian, so the floor changes only the joints that do not."""

GRIPPER_FLOOR = 0.05
"""Smallest scale of the gripper command in [0, 1] (0 open, 1 closed): 1/20 of the stroke,
~2 mm of finger travel. The demonstrations open and close it fully (scale ~0.5), so this binds
only for data where the gripper never moves."""

ROBOT_FLOORS = (JOINT_FLOOR_RAD,) * (STATE_DIM - 1) + (GRIPPER_FLOOR,)
"""Per-dimension floors of a robot vector: 6 joint angles (rad) + gripper command."""

SCALE_FLOORS: dict[str, tuple[float, ...]] = {
    OBS_STATE: ROBOT_FLOORS,
    ACTION: ROBOT_FLOORS,
    DELTA_ACTION: ROBOT_FLOORS,
}
"""Floors `Normalizer.from_stats` applies by default, per feature and dimension; they are saved
in the normaliser's config. A normaliser saved before floors existed loads with none."""


def _buffer_name(key: str) -> str:
    # Buffer names may not contain dots; feature names do ("observation.state").
    return key.replace(".", "__")


def _loc_scale(mode: str, stats: dict[str, Any], key: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The unfloored (loc, scale) of one feature in `mode`, each [F]."""
    needed = {"mean_std": ("mean", "std"), "quantile": ("q01", "q99"), "min_max": ("min", "max")}
    missing = [s for s in needed.get(mode, ()) if s not in stats]
    if missing:
        raise InvalidValueError(f"stats of {key!r} lack {missing} needed by mode {mode!r}")
    if mode == "identity":
        shape = torch.as_tensor(stats.get("mean", stats.get("min", [0.0]))).shape
        return torch.zeros(shape), torch.ones(shape)
    low, high = (torch.as_tensor(stats[s], dtype=torch.float32) for s in needed[mode])
    if mode == "mean_std":
        return low, high
    return (low + high) / 2, (high - low) / 2


def _floors(key: str, floor: Any, shape: tuple[int, ...]) -> list[float]:
    """`floor` (a number or one per dimension) as one float per dimension of `shape`, each at
    least `EPS`; kept in float64 so the saved config reads as written."""
    values = np.asarray(floor, dtype=np.float64)
    if values.ndim > 0 and values.size != int(np.prod(shape)):
        raise InvalidValueError(
            f"scale floors of {key!r} have shape {list(values.shape)}, the feature {list(shape)}"
        )
    if not np.isfinite(values).all() or (values < 0).any():
        raise InvalidValueError(f"scale floors of {key!r} must be finite and >= 0, got {floor}")
    values = values.reshape(shape) if values.ndim > 0 else np.broadcast_to(values, shape)
    return np.maximum(values, EPS).reshape(-1).tolist()


def _default_floors(
    stats: dict[str, dict[str, Any]], modes: dict[str, str]
) -> dict[str, tuple[float, ...]]:
    """`SCALE_FLOORS` of the features in `modes` whose stats have the floors' length."""
    return {
        key: floor
        for key, floor in SCALE_FLOORS.items()
        if key in modes
        and key in stats
        and _loc_scale(modes[key], stats[key], key)[1].numel() == len(floor)
    }


@dataclass(frozen=True)
class ScaleRow:
    """One feature dimension's scale: what the data spread is, and what the normaliser uses."""

    feature: str
    dim: int
    mode: str
    data_scale: float
    """std (mean_std) or half-range (quantile, min_max) of the data, in raw units."""
    floor: float
    scale: float
    """max(data_scale, floor): what `normalize` divides by."""

    @property
    def floored(self) -> bool:
        return self.data_scale < self.floor


def scale_report(
    stats: dict[str, dict[str, Any]],
    modes: dict[str, str] | None = None,
    floors: dict[str, Any] | None = None,
) -> list[ScaleRow]:
    """Each normalised dimension's data scale, floor and whether the floor binds.

    modes and floors default to what the policy uses (`DEFAULT_MODES`, and `SCALE_FLOORS` as
    `Normalizer.from_stats` applies them); a feature without stats is left out.
    """
    modes = DEFAULT_MODES if modes is None else modes
    floors = _default_floors(stats, modes) if floors is None else floors
    rows = []
    for key, mode in modes.items():
        if key not in stats or mode == "identity":
            continue
        _, data_scale = _loc_scale(mode, stats[key], key)
        floor = _floors(key, floors.get(key, 0.0), tuple(data_scale.shape))
        for dim, (value, low) in enumerate(
            zip(data_scale.reshape(-1).tolist(), floor, strict=True)
        ):
            rows.append(ScaleRow(key, dim, mode, value, low, max(value, low)))
    return rows


class Normalizer(nn.Module):
    """Per-feature affine normalisation: `normalize(x) = (x - loc) / scale`.

    Build it with `from_stats`; rebuild a saved one with `from_config(cfg)` followed by
    `load_state_dict(state)`. Tensors of shape [..., F] are normalised along their last dim F.
    """

    def __init__(
        self,
        modes: dict[str, str],
        shapes: dict[str, tuple[int, ...]],
        floors: dict[str, list[float]] | None = None,
    ) -> None:
        super().__init__()
        for mode in modes.values():
            check_name("normalisation mode", mode, MODES)
        if set(modes) != set(shapes):
            raise InvalidValueError(f"modes {sorted(modes)} and shapes {sorted(shapes)} differ")
        self.modes = dict(modes)
        self.shapes = {key: tuple(shape) for key, shape in shapes.items()}
        floors = floors or {}
        for key in floors:
            check_name("feature with floors", key, self.modes)
        # The floors the stats went through, flattened; saved in the config so that a checkpoint
        # says how it was built. The floored scales themselves are the buffers.
        self.floors = {key: _floors(key, f, self.shapes[key]) for key, f in floors.items()}
        for key, shape in self.shapes.items():
            self.register_buffer(f"{_buffer_name(key)}_loc", torch.zeros(shape))
            self.register_buffer(f"{_buffer_name(key)}_scale", torch.ones(shape))

    @classmethod
    def from_stats(
        cls,
        stats: dict[str, dict[str, Any]],
        modes: dict[str, str],
        floors: dict[str, Any] | None = None,
    ) -> "Normalizer":
        """stats: LeRobot `meta/stats.json` content (feature → {"mean", "std", "q01", ...}).

        floors: feature → the smallest scale per dimension (or one number), in raw units;
        `{}` floors nothing but `EPS`. By default `SCALE_FLOORS`, for the features it names that
        are the robot's vector (a feature of another length has no default floor: pass its
        floors). Identity features are never scaled, so they take no floor.
        """
        for mode in modes.values():
            check_name("normalisation mode", mode, MODES)
        for key in modes:
            check_name("feature with stats", key, stats)
        floors = _default_floors(stats, modes) if floors is None else floors
        locs_scales = {}
        used_floors = {}
        for key, mode in modes.items():
            loc, scale = _loc_scale(mode, stats[key], key)
            if mode != "identity" and key in floors:
                used_floors[key] = _floors(key, floors[key], tuple(scale.shape))
                floor = torch.tensor(used_floors[key], dtype=scale.dtype).reshape(scale.shape)
                scale = torch.maximum(scale, floor)
            locs_scales[key] = loc, scale.clamp_min(EPS)
        shapes = {key: tuple(loc.shape) for key, (loc, _) in locs_scales.items()}
        normalizer = cls(modes, shapes, used_floors)
        for key, (loc, scale) in locs_scales.items():
            normalizer.get_buffer(f"{_buffer_name(key)}_loc").copy_(loc)
            normalizer.get_buffer(f"{_buffer_name(key)}_scale").copy_(scale)
        return normalizer

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "Normalizer":
        """Rebuild from `config()`; a config saved before floors existed has none (its scales,
        in the state dict, were never floored)."""
        shapes = {k: tuple(v) for k, v in config["shapes"].items()}
        return cls(config["modes"], shapes, config.get("floors", {}))

    def config(self) -> dict[str, Any]:
        """JSON-able description; the values themselves live in `state_dict()`."""
        return {
            "modes": dict(self.modes),
            "shapes": {k: list(v) for k, v in self.shapes.items()},
            "floors": {k: list(v) for k, v in self.floors.items()},
        }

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
