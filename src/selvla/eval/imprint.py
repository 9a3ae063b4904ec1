"""Where a carried wire presses the tactile gel, under the expert and under a policy.

The tactile view decides the wire task: a thin wire's imprint is a band of fewer rows than a
thick one's. The scripted expert grasps every wire at one height, so in its demonstrations the
band lies on the same rows every time; a policy's own grasps land higher or lower on the finger
and move it. This module measures the band on every transporting step of wire-selection
episodes (`WorkCellEnv.tactile_indentation`): how many rows it covers and where its centre lies,
grouped by the carried wire's thickness. For a policy it can also *move* the band, before the
policy sees the tactile image, to the rows the demonstrations show it on: a diagnostic with the
simulator's knowledge of the gel (no sensor gives it), which says whether the position alone
costs the policy its decision.

Knows the wire task (`WireSelection.held_wire`, its `thick` wire) and the env; not training.
"""

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from selvla.core.constants import ENV_OBS_PIXELS, INFO_WORLD_PHASE, PLACES, TACTILE_VIEW
from selvla.core.errors import InvalidValueError
from selvla.eval.closed_loop import ClosedLoop
from selvla.eval.wilson import rate_with_interval
from selvla.model.policy import Policy
from selvla.sim import WorkCellEnv, make_env
from selvla.sim.tasks.wire_selection import WireSelection

TASK = "wire_selection"
CARRYING = "transporting"
"""The phase whose frames are measured: the wire is held and the thickness decides the bin."""
PERCENTILES = {"median": 50, "p5": 5, "p95": 95}


def band(press: np.ndarray) -> tuple[int, float] | None:
    """(rows, centre row) of the imprint in a gel indentation float32[H, W] (`rows`: the rows
    anything presses, `centre`: their mean index), or None when nothing presses."""
    rows = np.flatnonzero(press.max(axis=1) > 0)
    return (len(rows), float(rows.mean())) if len(rows) else None


def moved_rows(image: np.ndarray, centre: float, target: float) -> np.ndarray:
    """`image` [H, W, 3] rolled along its rows so that a band centred on row `centre` lies on
    row `target` (nearest whole row)."""
    return np.roll(image, round(target - centre), axis=0)


@dataclass
class Imprints:
    """Imprint bands of carried wires: rows and centre rows by thickness, and where the wires
    ended (`PLACES`)."""

    rows: dict[str, list[int]] = field(default_factory=lambda: {"thin": [], "thick": []})
    centres: dict[str, list[float]] = field(default_factory=lambda: {"thin": [], "thick": []})
    places: list[str] = field(default_factory=list)

    def add(self, env: WorkCellEnv, phase: str) -> tuple[int, float] | None:
        """Measure the band of the wire the gripper holds now, if it is being carried."""
        task = env.task
        assert isinstance(task, WireSelection)
        wire = task.held_wire(env.data)
        found = band(env.tactile_indentation()) if wire is not None else None
        if found is None or phase != CARRYING:
            return found
        kind = "thick" if wire == task.thick else "thin"
        self.rows[kind].append(found[0])
        self.centres[kind].append(found[1])
        return found

    def centre_row(self) -> float:
        """The median centre row of every band measured, thin and thick."""
        return float(np.median(self.centres["thin"] + self.centres["thick"]))

    def finish(self, env: WorkCellEnv) -> None:
        """Record where each wire of the episode ended."""
        self.places.extend(env.task.places(env.model, env.data).values())

    def summary(self) -> dict[str, Any]:
        """{"thin" / "thick": {"frames", "rows": {mean, median}, "centre": {median, p5, p95}},
        "rows_difference" (thick minus thin, means), "places": {place: count},
        "wrong_bin": rate of the wires brought to a bin that went to the other one}."""
        out: dict[str, Any] = {}
        for kind in ("thin", "thick"):
            rows, centres = np.array(self.rows[kind]), np.array(self.centres[kind])
            out[kind] = {
                "frames": len(rows),
                "rows": _stats(rows, "mean", "median"),
                "centre": _stats(centres, "median", "p5", "p95"),
            }
        out["rows_difference"] = _difference(out)
        out["places"] = {p: self.places.count(p) for p in PLACES}
        binned = out["places"]["target"] + out["places"]["other_target"]
        out["wrong_bin"] = rate_with_interval(out["places"]["other_target"], binned)
        return out


def expert_imprints(seeds: Iterable[int], image_size: int) -> Imprints:
    """The scripted expert carrying both wires of each layout."""
    env = make_env(TASK, image_size=image_size, views=())
    found = Imprints()
    try:
        for seed in seeds:
            env.reset(seed=seed)
            for _ in range(env.max_steps):
                _, _, terminated, truncated, info = env.step(env.expert_action())
                found.add(env, str(info[INFO_WORLD_PHASE]))
                if terminated or truncated:
                    break
            found.finish(env)
    finally:
        env.close()
    return found


def policy_imprints(
    policy: Policy, seeds: Iterable[int], move_to: float | None = None, **loop: Any
) -> Imprints:
    """`policy` in closed loop on each layout (`ClosedLoop`, its keyword arguments `loop`);
    with `move_to`, every tactile image that shows a band is first rolled so that the band's
    centre lies on that row (`moved_rows`)."""
    if TACTILE_VIEW not in policy.config.views:
        name = policy.config.name
        raise InvalidValueError(f"preset {name!r} has no {TACTILE_VIEW} view to measure")
    env = make_env(TASK, image_size=policy.config.dims.image_size, views=policy.config.views)
    found = Imprints()
    try:
        for seed in seeds:
            episode = ClosedLoop(policy, env, seed, **loop)
            for _ in episode.steps():
                imprint = found.add(env, str(episode.info[INFO_WORLD_PHASE]))
                if move_to is not None and imprint is not None:
                    pixels = episode.obs[ENV_OBS_PIXELS]
                    pixels[TACTILE_VIEW] = moved_rows(pixels[TACTILE_VIEW], imprint[1], move_to)
            found.finish(env)
    finally:
        env.close()
    return found


def _stats(values: np.ndarray, *names: str) -> dict[str, float | None]:
    """Named statistics ("mean", "median", "p5", "p95") of `values`; None for no values."""
    if not len(values):
        return {name: None for name in names}
    return {
        name: float(values.mean() if name == "mean" else np.percentile(values, PERCENTILES[name]))
        for name in names
    }


def _difference(out: dict[str, Any]) -> float | None:
    thick, thin = out["thick"]["rows"]["mean"], out["thin"]["rows"]["mean"]
    return None if thick is None or thin is None else thick - thin
