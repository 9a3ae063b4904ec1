"""Where a carried wire presses the tactile gel, under the expert and under a policy.

The tactile view decides the wire task: a thin wire's imprint is a band of fewer rows than a
thick one's. The scripted expert grasps every wire at one height, so in its demonstrations the
band lies on the same rows every time; a policy's own grasps land higher or lower on the
finger, and an arm that moves while the jaw closes ratchets the wire toward the palm. This
module measures the band on every transporting step of wire-selection episodes
(`WorkCellEnv.tactile_indentation`): how many rows it covers, how wide it is across the wire,
where its centre lies and how far it moved from where the jaw first held the wire, grouped by
the carried wire's thickness, and, wire by wire, whether the bands of a wire that ended in the
wrong bin were unlike those of one that ended in its own (on the gel's edge, or as wide as the
other thickness's). These are places on the gel: the tactile image shows the band moved to its
middle row (`TactileConfig.centre_contact`) unless that is turned off. For a policy it can also
*move* the band, before the policy sees the tactile image, to another row: a diagnostic with the
simulator's knowledge of the gel, which says whether the position alone costs the policy its
decision.

Knows the wire task (`WireSelection.held_wire`, its `thick` wire) and the env; not training.
"""

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from selvla.core.constants import ENV_OBS_PIXELS, INFO_WORLD_PHASE, PLACES, TACTILE_VIEW
from selvla.core.errors import InvalidValueError
from selvla.data.normalizer import JOINT_FLOOR_RAD
from selvla.data.sim_expert import DART_STREAM
from selvla.eval.closed_loop import ClosedLoop
from selvla.eval.rollout import chunk_executor
from selvla.eval.wilson import rate_with_interval
from selvla.model.policy import Policy
from selvla.sim import JointNoise, WorkCellEnv, action_scale, make_env
from selvla.sim.tasks.wire_selection import WIRES, WireSelection

TASK = "wire_selection"
CARRYING = "transporting"
"""The phase whose frames are measured: the wire is held and the thickness decides the bin."""
PERCENTILES = {"median": 50, "p5": 5, "p95": 95}


class Band(NamedTuple):
    """A carried wire's imprint in one tactile frame."""

    rows: int
    """How many rows anything presses."""
    width: float
    """The median over the columns that press of how many rows press in each: the band's
    width across the wire, which a wire lying aslant on the gel does not widen as it does
    `rows`."""
    centre: float
    """The mean index of the rows that press."""
    clipped: bool
    """Whether it touches the gel's first or last row (part of it may lie off the gel)."""


def band(press: np.ndarray) -> Band | None:
    """The imprint in a gel indentation float32[H, W], or None when nothing presses."""
    pressed = press > 0
    rows = np.flatnonzero(pressed.any(axis=1))
    if not len(rows):
        return None
    per_column = pressed.sum(axis=0)
    width = float(np.median(per_column[per_column > 0]))
    clipped = bool(rows[0] == 0 or rows[-1] == len(press) - 1)
    return Band(len(rows), width, float(rows.mean()), clipped)


def moved_rows(image: np.ndarray, centre: float, target: float) -> np.ndarray:
    """`image` [H, W, 3] rolled along its rows so that a band centred on row `centre` lies on
    row `target` (nearest whole row)."""
    return np.roll(image, round(target - centre), axis=0)


@dataclass
class Carry:
    """One wire carried in one episode: its thickness ("thin" or "thick"), its band on every
    transporting step, where it ended (`PLACES`), and where the jaw first held it."""

    kind: str
    bands: list[Band] = field(default_factory=list)
    place: str = ""
    held_at: float | None = None
    """The band's centre row on the first step both fingers held the wire (as the jaw closed)."""

    def travel(self) -> float:
        """Rows the band's centre spanned while the wire was carried (max minus min)."""
        centres = [b.centre for b in self.bands]
        return max(centres) - min(centres)

    def drift(self) -> float:
        """Rows the band moved from where the jaw first held the wire to where it was carried."""
        assert self.held_at is not None
        return self.bands[0].centre - self.held_at

    def whole_width(self) -> float | None:
        """The median width of its bands that lie whole on the gel; None if every band is
        clipped."""
        widths = [b.width for b in self.bands if not b.clipped]
        return float(np.median(widths)) if widths else None

    def clipped_share(self) -> float:
        """The share of its bands clipped at the gel's edge."""
        return float(np.mean([b.clipped for b in self.bands]))


@dataclass
class Imprints:
    """The carried wires (`carries`, in the order their episodes finished) and where every wire
    ended (`places`, carried or not)."""

    carries: list[Carry] = field(default_factory=list)
    places: list[str] = field(default_factory=list)
    _carrying: dict[str, Carry] = field(default_factory=dict, repr=False)

    def add(self, env: WorkCellEnv, phase: str, press: np.ndarray) -> Band | None:
        """Measure the band of the wire the gripper holds now in `press`, the gel's indentation
        float32[H, W] now (`WorkCellEnv.tactile_indentation`), kept if it is being carried."""
        task = env.task
        assert isinstance(task, WireSelection)
        wire = task.held_wire(env.data)
        found = band(press) if wire is not None else None
        if found is not None:
            if wire not in self._carrying:
                kind = "thick" if wire == task.thick else "thin"
                self._carrying[str(wire)] = Carry(kind, held_at=found.centre)
            if phase == CARRYING:
                self._carrying[str(wire)].bands.append(found)
        return found

    def bands(self, kind: str) -> list[Band]:
        """Every band of `kind`'s carried wires."""
        return [b for carry in self.carries if carry.kind == kind for b in carry.bands]

    def centre_row(self) -> float:
        """The median centre row of every band measured, thin and thick."""
        return float(np.median([b.centre for b in self.bands("thin") + self.bands("thick")]))

    def finish(self, env: WorkCellEnv) -> None:
        """Record where each wire of the episode ended, and close its carries."""
        places = env.task.places(env.model, env.data)
        for subtask, wire in zip(env.task.spec.subtasks, WIRES, strict=True):
            self.places.append(places[subtask])
            if wire in self._carrying and self._carrying[wire].bands:
                carry = self._carrying[wire]
                carry.place = places[subtask]
                self.carries.append(carry)
        self._carrying = {}

    def summary(self) -> dict[str, Any]:
        """{"thin" / "thick": {"frames", "rows" and "width": {mean, median}, "centre": {median,
        p5, p95}, "clipped": the share of its frames with the band on the gel's edge, "drift":
        {median, p5, p95} and "travel": {median, p95} over its carries of `Carry.drift` and
        `Carry.travel`},
        "rows_difference" (thick minus thin, means), "width_auc" (over the carries with a
        whole band, the chance a thick one's `Carry.whole_width` exceeds a thin one's: 1 when
        the width always tells them apart, 0.5 when never), "places": {place: count},
        "wrong_bin": rate of the wires brought to a bin that went to the other one,
        "by_place": {"target" / "other_target": {"thin" / "thick": the carries that ended
        there: "carries", "clipped" (the mean share of their frames clipped), and of the
        carries with a whole band, "whole": how many, "width" (the mean over them of
        `Carry.whole_width`), "width_says_other" (the share whose whole width lies on the other
        thickness's side of the midpoint between the two thicknesses' median whole-band
        widths)}}}. Medians, because a wire turned along the finger presses many rows in a few
        columns."""
        out: dict[str, Any] = {}
        for kind in ("thin", "thick"):
            bands = self.bands(kind)
            out[kind] = {
                "frames": len(bands),
                "rows": _stats(np.array([b.rows for b in bands]), "mean", "median"),
                "width": _stats(np.array([b.width for b in bands]), "mean", "median"),
                "centre": _stats(np.array([b.centre for b in bands]), "median", "p5", "p95"),
                "clipped": float(np.mean([b.clipped for b in bands])) if bands else None,
                "drift": _stats(
                    np.array([c.drift() for c in self.carries if c.kind == kind]),
                    "median",
                    "p5",
                    "p95",
                ),
                "travel": _stats(
                    np.array([c.travel() for c in self.carries if c.kind == kind]),
                    "median",
                    "p95",
                ),
            }
        out["rows_difference"] = _difference(out)
        out["places"] = {p: self.places.count(p) for p in PLACES}
        binned = out["places"]["target"] + out["places"]["other_target"]
        out["wrong_bin"] = rate_with_interval(out["places"]["other_target"], binned)
        whole = [[b.rows for b in self.bands(kind) if not b.clipped] for kind in ("thin", "thick")]
        midpoint = float(np.mean([np.median(w) for w in whole])) if all(whole) else None
        out["width_auc"] = _auc(
            *(_whole_widths([c for c in self.carries if c.kind == k]) for k in ("thin", "thick"))
        )
        out["by_place"] = {
            place: {
                kind: _carries(
                    [c for c in self.carries if c.place == place and c.kind == kind], midpoint
                )
                for kind in ("thin", "thick")
            }
            for place in ("target", "other_target")
        }
        return out


def _whole_widths(carries: list[Carry]) -> np.ndarray:
    """The whole-band width of each of `carries` that has a whole band."""
    return np.array([w for w in (c.whole_width() for c in carries) if w is not None])


def _auc(thin: np.ndarray, thick: np.ndarray) -> float | None:
    """The chance that a thick carry's width exceeds a thin one's (ties count half); None
    without both."""
    if not len(thin) or not len(thick):
        return None
    greater = thick[:, None] > thin[None, :]
    return float(greater.mean() + 0.5 * (thick[:, None] == thin[None, :]).mean())


def _carries(carries: list[Carry], midpoint: float | None) -> dict[str, Any]:
    """What the bands of `carries` (all of one thickness) show: see `Imprints.summary`."""
    widths = _whole_widths(carries)
    say_other = None
    if len(widths) and midpoint is not None:
        thick = carries[0].kind == "thick"
        say_other = float(np.mean(widths < midpoint if thick else widths > midpoint))
    return {
        "carries": len(carries),
        "clipped": float(np.mean([c.clipped_share() for c in carries])) if carries else None,
        "whole": len(widths),
        "width": float(widths.mean()) if len(widths) else None,
        "width_says_other": say_other,
    }


def expert_imprints(
    seeds: Iterable[int], image_size: int, noise: float = 0.0, close_hold: int = 0
) -> Imprints:
    """The scripted expert carrying both wires of each layout; with `noise` > 0, its joint
    targets perturbed as a DART demonstration's are (σ in normalised action units, the same
    scale and per-seed stream as `selvla.data.sim_expert`); with `close_hold` > 0, those
    actions executed with a blocking close of that many steps (`CloseHold`)."""
    env = make_env(TASK, image_size=image_size, views=())
    scale = action_scale(env, floor=JOINT_FLOOR_RAD) if noise > 0 else None
    found = Imprints()
    try:
        for seed in seeds:
            env.reset(seed=seed)
            perturb = None
            if scale is not None:
                perturb = JointNoise(noise, scale, np.random.default_rng([seed, DART_STREAM]))
            executor = chunk_executor(1, None, close_hold=close_hold)
            for step in range(env.max_steps):
                action = env.expert_action()
                action = action if perturb is None else perturb(action)
                executor.add(step, np.asarray(action, np.float32)[None])
                _, _, terminated, truncated, info = env.step(executor.action(step))
                found.add(env, str(info[INFO_WORLD_PHASE]), env.tactile_indentation())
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
    centre lies on that row (`moved_rows`), from where the image shows it
    (`TactileSensor.shown`)."""
    if TACTILE_VIEW not in policy.config.views:
        name = policy.config.name
        raise InvalidValueError(f"preset {name!r} has no {TACTILE_VIEW} view to measure")
    env = make_env(TASK, image_size=policy.config.dims.image_size, views=policy.config.views)
    found = Imprints()
    try:
        for seed in seeds:
            episode = ClosedLoop(policy, env, seed, **loop)
            for _ in episode.steps():
                press = env.tactile_indentation()
                imprint = found.add(env, str(episode.info[INFO_WORLD_PHASE]), press)
                if move_to is not None and imprint is not None:
                    pixels = episode.obs[ENV_OBS_PIXELS]
                    shown = band(env.tactile.shown(press))
                    assert shown is not None  # centring moves a band, never removes it
                    pixels[TACTILE_VIEW] = moved_rows(pixels[TACTILE_VIEW], shown.centre, move_to)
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
