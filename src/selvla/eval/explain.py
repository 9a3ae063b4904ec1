"""Explain a routed policy in closed loop: where its router looks on the wrist view, step by step.

Owns one episode of a policy in one env (its chunks executed as `selvla eval` executes them) during
which every `every`-th observation is explained: the router's weights, the saliency of each
routed view's weight over the pixels of the view the router reads (`selvla.model.saliency`),
the faithfulness check of that map, the simulator's segmentation of the wrist view and the phase
read from the world. `explain_run` writes the key-frame figure, the episode video and a JSON of it.

Knows the sim through `make_env` and the wrist segmentation, the policy through its router.
"""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from selvla.core import atomic
from selvla.core.constants import (
    ENV_OBS_AGENT_POS,
    ENV_OBS_PIXELS,
    FPS,
    INFO_SUBTASK_SUCCESS,
    INFO_TASK,
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE,
    ROUTED_VIEWS,
)
from selvla.core.errors import InvalidValueError, check_name
from selvla.eval.attention import PhaseOverlap, region_masks
from selvla.eval.closed_loop import ClosedLoop
from selvla.eval.explain_figure import pick_key_frames, plot_key_frames, write_overlay_video
from selvla.eval.rollout import (
    EXECUTE_STEPS,
    TEMPORAL_ENSEMBLE,
    VALIDATION_SEED_START,
    check_coefficient,
)
from selvla.model.policy import Policy, load_policy
from selvla.model.saliency import METHODS, deletion_check, router_weight_fn, saliency
from selvla.sim import make_env
from selvla.sim.segmentation import GRIPPER, OBJECT_REGIONS, WristSegmentation, region_geoms


@dataclass(frozen=True)
class ExplainConfig:
    """How to explain one episode.

    Attributes:
        method: a saliency method of `selvla.model.saliency.METHODS`.
        patch / stride: occlusion square side and step, pixels (at 64 px: 8 and 4, 225 squares).
        ig_steps: Riemann steps of integrated gradients.
        every: explain every this many control steps (1 = every step).
        execute_steps / temporal_ensemble: how predicted chunks are executed, as in
            `selvla eval` (`RolloutConfig`; by default temporally ensembled, a query every step).
        max_steps: episode cap; None = the task's.
        check_window: side of the faithfulness check's windows; 0 = a quarter of the image side.
        check_random: random windows per explained frame in the faithfulness check.
    """

    method: str = "occlusion"
    patch: int = 8
    stride: int = 4
    ig_steps: int = 32
    every: int = 1
    execute_steps: int = EXECUTE_STEPS
    temporal_ensemble: float | None = TEMPORAL_ENSEMBLE
    max_steps: int | None = None
    check_window: int = 0
    check_random: int = 4

    def __post_init__(self) -> None:
        check_name("saliency method", self.method, METHODS)
        for name in ("patch", "stride", "ig_steps", "every", "execute_steps", "check_random"):
            if getattr(self, name) < 1:
                raise InvalidValueError(f"explain {name}={getattr(self, name)}: expected >= 1")
        check_coefficient(self.temporal_ensemble)

    def method_options(self) -> dict[str, int]:
        if self.method == "occlusion":
            return {"patch": self.patch, "stride": self.stride}
        return {"steps": self.ig_steps}


@dataclass
class ExplainedEpisode:
    """One explained episode; arrays run over the F explained frames (steps `steps`)."""

    task: str
    seed: int
    views: tuple[str, ...]  # the routed views, in weight order
    read_view: str  # the view whose pixels the maps cover
    method: str
    steps: list[int] = field(default_factory=list)
    phases: list[str] = field(default_factory=list)
    images: list[np.ndarray] = field(default_factory=list)  # uint8 [H, W, 3]
    ids: list[np.ndarray] = field(default_factory=list)  # int32 [H, W] wrist segmentation
    maps: list[np.ndarray] = field(default_factory=list)  # float32 [K-1, H, W]
    weights: list[np.ndarray] = field(default_factory=list)  # float32 [K-1]
    oracle: list[np.ndarray] = field(default_factory=list)  # float32 [K-1]
    control_maps: list[np.ndarray] = field(default_factory=list)  # [K-1, H, W], if a control
    check_top: list[float] = field(default_factory=list)
    check_random: list[float] = field(default_factory=list)
    subtask_success: dict[str, bool] = field(default_factory=dict)
    length: int = 0  # control steps the episode ran

    def combined(self, frame: int, control: bool = False) -> np.ndarray:
        """The map of the whole weight vector at a frame: the sum over views [H, W] (of the
        control router's maps with `control`)."""
        return (self.control_maps if control else self.maps)[frame].sum(0)

    def overlap(self, groups: dict[str, np.ndarray], control: bool = False) -> PhaseOverlap:
        """Per-phase scene overlap of the combined maps (`selvla.eval.attention`)."""
        overlap = PhaseOverlap()
        for f, phase in enumerate(self.phases):
            masks = region_masks(self.ids[f], groups, OBJECT_REGIONS[self.task], GRIPPER)
            overlap.add(phase, self.combined(f, control), masks)
        return overlap


class _Explainer:
    """Explains single observations of one policy (router function, map, check)."""

    def __init__(
        self, policy: Policy, config: ExplainConfig, seed: int, control: Policy | None = None
    ) -> None:
        assert policy.router is not None
        self.policy, self.config, self.control = policy, config, control
        self.read_view = policy.router.reads_view
        self.rng = np.random.default_rng(seed)

    def frame(self, episode: ExplainedEpisode, obs: dict[str, Any], prompt: str) -> None:
        cfg = self.config
        image = torch.from_numpy(np.asarray(obs[ENV_OBS_PIXELS][self.read_view])).float()
        state = torch.from_numpy(np.asarray(obs[ENV_OBS_AGENT_POS], dtype=np.float32))
        fn = router_weight_fn(self.policy, prompt, state)
        maps = saliency(fn, image, cfg.method, **cfg.method_options())
        with torch.no_grad():
            weights = fn(image[None])[0]
        window = cfg.check_window or max(1, image.shape[0] // 4)
        check = deletion_check(fn, image, maps.sum(0), window, self.rng, cfg.check_random)
        episode.maps.append(maps.cpu().numpy().astype(np.float32))
        episode.weights.append(weights.cpu().numpy().astype(np.float32))
        episode.check_top.append(check["top"])
        episode.check_random.append(check["random"])
        if self.control is not None:  # another router's maps of the same observation
            control = router_weight_fn(self.control, prompt, state)
            maps = saliency(control, image, cfg.method, **cfg.method_options())
            episode.control_maps.append(maps.cpu().numpy().astype(np.float32))


def explain_episode(
    policy: Policy,
    task: str,
    seed: int,
    config: ExplainConfig = ExplainConfig(),
    *,
    image_size: int | None = None,
    control: Policy | None = None,
    progress: bool = True,
) -> tuple[ExplainedEpisode, dict[str, np.ndarray]]:
    """Run one closed-loop episode of `policy` on `task` (layout `seed`) and explain it.

    `control`, a router of the same inputs (e.g. an untrained one), is explained on the same
    observations: a reference for what any router's maps would show on these images.
    Returns the explained episode and the task's region → geom ids of the wrist segmentation.
    """
    if policy.router is None:
        raise InvalidValueError(
            f"preset {policy.config.name!r} has no router: there is nothing to explain"
        )
    env = make_env(
        task, image_size=image_size or policy.config.dims.image_size, views=policy.config.views
    )
    segmentation = WristSegmentation(env)
    explainer = _Explainer(policy, config, seed, control)
    episode = ExplainedEpisode(
        task, seed, tuple(policy.config.routed_views), explainer.read_view, config.method
    )
    loop = ClosedLoop(
        policy,
        env,
        seed,
        execute_steps=config.execute_steps,
        temporal_ensemble=config.temporal_ensemble,
        max_steps=config.max_steps,
    )
    try:
        for step in loop.steps(progress=f"explain {task}" if progress else None):
            if step % config.every == 0:
                _record(episode, explainer, segmentation, loop.obs, loop.info, step)
        episode.length = loop.length
        success = loop.info[INFO_SUBTASK_SUCCESS]
        episode.subtask_success = {k: bool(v) for k, v in success.items()}
        return episode, region_geoms(env.model, task)
    finally:
        segmentation.close()
        env.close()


def _record(
    episode: ExplainedEpisode,
    explainer: _Explainer,
    segmentation: WristSegmentation,
    obs: dict[str, Any],
    info: dict[str, Any],
    step: int,
) -> None:
    """Explain the observation the next action is chosen on, and log what the scene holds."""
    explainer.frame(episode, obs, str(info[INFO_TASK]))
    episode.steps.append(step)
    # The phase read from the world: the expert's stage machine moves on by timeout under a policy.
    episode.phases.append(str(info[INFO_WORLD_PHASE]))
    episode.images.append(np.asarray(obs[ENV_OBS_PIXELS][explainer.read_view]).copy())
    episode.ids.append(segmentation.render())
    episode.oracle.append(np.asarray(info[INFO_WORLD_ORACLE_CAMERAS], dtype=np.float32))


def faithfulness(episodes: list[ExplainedEpisode]) -> dict[str, Any]:
    """The deletion check over every explained frame: mean L1 weight change from hiding the
    map's top window vs random windows, and the share of frames where the top one changes it
    more (frames where neither changes it at all are left out)."""
    top = np.array([v for e in episodes for v in e.check_top])
    random = np.array([v for e in episodes for v in e.check_random])
    moved = (top > 0) | (random > 0)
    return {
        "frames": int(moved.sum()),
        "top_window_change": float(top[moved].mean()) if moved.any() else None,
        "random_window_change": float(random[moved].mean()) if moved.any() else None,
        "top_beats_random": float((top[moved] > random[moved]).mean()) if moved.any() else None,
    }


def load_routed_run(
    run_dir: str | Path, seeds: list[int], step: int | None = None
) -> tuple[Policy, dict[str, Any]]:
    """The exported policy of a training run (the final one, or the one exported at `step`,
    also while the run still trains) and its record; refuses seeds it was trained on."""
    from selvla.train.run_folder import policy_dir, read_run

    run = Path(run_dir)
    record = read_run(run, step)
    overlap = sorted(set(seeds) & set(record.get("data", {}).get("seeds", [])))
    if overlap:
        raise InvalidValueError(
            f"seeds {overlap[:5]} were training seeds of {run}; explain unseen layouts "
            f"(e.g. --seed {VALIDATION_SEED_START})"
        )
    policy = load_policy(policy_dir(run, step))
    if not isinstance(policy, Policy):
        # saliency differentiates a router weight through SelVLA's own image encoder and router
        # (`selvla.model.saliency`); a routed pi0's router reads SigLIP tokens instead.
        raise InvalidValueError(
            f"run {run} trained a {policy.config.name} policy: router saliency explains only "
            "SelVLA's own policy (it differentiates through its image encoder and router; a "
            "routed pi0's router reads SigLIP tokens, which it does not reach)"
        )
    return policy, record


def _key_frame_rows(episode: ExplainedEpisode, frames: np.ndarray) -> list[dict[str, Any]]:
    return [
        {
            "step": episode.steps[f],
            "phase": episode.phases[f],
            "weights": dict(zip(episode.views, episode.weights[f].tolist(), strict=True)),
            "oracle": dict(zip(episode.views, episode.oracle[f].tolist(), strict=True)),
            "saliency_peak": float(episode.combined(f).max()),
        }
        for f in frames
    ]


def _in_routed_order(values: np.ndarray, views: tuple[str, ...]) -> np.ndarray:
    """Weights [K-1] in `views` order → `ROUTED_VIEWS` order (what the video bars draw)."""
    return np.array([values[views.index(v)] if v in views else np.nan for v in ROUTED_VIEWS])


def _spacing(steps: list[int]) -> int:
    """Control steps between explained frames (the video plays them in real time)."""
    return max(1, steps[1] - steps[0]) if len(steps) > 1 else 1


def write_explanation(episode: ExplainedEpisode, out_dir: Path, title: str) -> dict[str, Path]:
    """The key-frame figure (PNG) and the episode video (MP4) of an explained episode."""
    frames = pick_key_frames(episode.phases)
    stem = f"explain_{episode.task}_{episode.seed}"
    figure = plot_key_frames(
        [episode.images[f] for f in frames],
        [episode.combined(f) for f in frames],
        [episode.weights[f] for f in frames],
        [episode.oracle[f] for f in frames],
        [f"{episode.phases[f]} (t={episode.steps[f]})" for f in frames],
        episode.views,
        out_dir / f"{stem}.png",
        title,
    )
    heats = [episode.combined(f) for f in range(len(episode.steps))]
    video = write_overlay_video(
        episode.images,
        heats,
        [_in_routed_order(w, episode.views) for w in episode.weights],
        [_in_routed_order(o, episode.views) for o in episode.oracle],
        [
            f"t={s} {p} ({episode.method})"
            for s, p in zip(episode.steps, episode.phases, strict=True)
        ],
        out_dir / f"{stem}.mp4",
        fps=max(1, round(FPS / _spacing(episode.steps))),
    )
    return {"figure": figure, "video": video}


def explain_run(
    run_dir: str | Path,
    task: str,
    seed: int,
    config: ExplainConfig = ExplainConfig(),
    *,
    out_dir: str | Path | None = None,
    policy_step: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """`selvla explain`: explain one closed-loop episode of a run (its final policy, or the one
    exported at `policy_step`); write the key-frame figure, the video and
    `explain_<task>_<seed>.json` into `out_dir` (default `RUN/explain`)."""
    from selvla.sim import TASK_NAMES

    task = check_name("task", task, TASK_NAMES)
    policy, record = load_routed_run(run_dir, [seed], policy_step)
    image_size = int(record.get("image_size") or policy.config.dims.image_size)
    episode, groups = explain_episode(
        policy, task, seed, config, image_size=image_size, progress=progress
    )
    out = Path(out_dir) if out_dir else Path(run_dir) / "explain"
    at = f" at step {policy_step}" if policy_step is not None else ""
    title = (
        f"{policy.config.name} ({Path(run_dir).name}{at}), {task}, seed {seed}: router saliency "
        f"({config.method}) over the {episode.read_view} view"
    )
    files = write_explanation(episode, out, title)
    summary = {
        "run": str(run_dir),
        "policy_step": policy_step,
        "trained_steps": record.get("train", {}).get("steps"),
        "task": task,
        "seed": seed,
        "config": dataclasses.asdict(config),
        "read_view": episode.read_view,
        "steps": episode.length,
        "subtask_success": episode.subtask_success,
        "key_frames": _key_frame_rows(episode, pick_key_frames(episode.phases)),
        "scene_overlap": episode.overlap(groups).summary(),
        "faithfulness": faithfulness([episode]),
        "files": {name: str(path) for name, path in files.items()},
    }
    atomic.write_json(out / f"explain_{task}_{seed}.json", summary)
    return summary
