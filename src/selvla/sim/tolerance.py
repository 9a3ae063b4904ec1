"""The tolerance sweep: how much action error the work cell forgives its scripted expert.

The expert's executed joint targets are perturbed in normalised action units, the units a policy
predicts in: one unit of joint i is `scale_i = (q99_i - q01_i) / 2` rad, the quantile scale of the
policy's action normaliser, computed here from the expert's own demonstrations (`SCALE_SEEDS`,
actions of every step) and floored as the normaliser floors it (the caller passes the floor:
`selvla.data.normalizer.JOINT_FLOOR_RAD`, which `sim` may not import). Only the six joint
targets are perturbed: the gripper command is left as the expert gave it. The expert never sees
the noise (it plans from its own previous command), so each cell measures the physical margin of
the task.

Cells (`PERTURBATIONS`):
- iid: a fresh draw `N(0, sigma²)` per joint and step (σ 0.02, 0.05, 0.08).
- chunked: the reading of issue 11's "16-step open-loop chunks + σ 0.05" used here. A policy that
  executes 16-step chunks predicted from one observation makes an error that is correlated over
  the chunk; so one draw is held for `chunk` steps and redrawn at each chunk boundary. (The expert
  itself is already open loop in the arm's state, so "replanning only every 16 steps" would change
  nothing but the rare stage switch; the held error is what a chunked policy adds.)

Each episode's noise comes from `numpy.random.default_rng(seed)`, so the sweep is deterministic for
a seed and cells with the same chunk share their draws (common random numbers; only σ differs). The
tool displacement is the distance between the tcp of the perturbed and of the clean target
(`selvla.sim.kinematics.tcp_position`), the error the noise commands at the gripper, RMS over the
steps of a cell; where the arm ends up is left to the physics, and shows in the success rates.

Owns the perturbation loop and per-cell counts; confidence intervals are the caller's (the
benchmark), since `sim` may not import `eval`. Knows nothing of datasets or policies.
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from selvla.core.constants import INFO_SUBTASK_SUCCESS
from selvla.core.errors import InvalidValueError
from selvla.sim.env import WorkCellEnv
from selvla.sim.joint_noise import JointNoise
from selvla.sim.kinematics import tcp_position
from selvla.sim.rollout import run_expert

SWEEP_FIRST_SEED = 50_000
"""Sweep episodes use seeds from here: disjoint from demonstration (0..) and test (100000..)."""

SCALE_SEEDS = tuple(range(10))
"""Expert demonstrations whose actions define one normalised unit per joint."""

SCALE_FLOOR = 1e-6
"""Default floor of a joint's scale (rad): only keeps a still joint's scale positive. The sweep
passes the normaliser's physical floor instead."""


@dataclass(frozen=True)
class Perturbation:
    """One cell of the sweep.

    Attributes:
        name: the cell's key in results, e.g. "iid_0.05".
        sigma: standard deviation of the noise on each joint target, in normalised units.
        chunk: control steps one draw is held (1 = iid per step).
    """

    name: str
    sigma: float
    chunk: int = 1

    def __post_init__(self) -> None:
        if self.sigma < 0:
            raise InvalidValueError(f"perturbation {self.name}: sigma must be >= 0")
        if self.chunk < 1:
            raise InvalidValueError(f"perturbation {self.name}: chunk must be >= 1")


PERTURBATIONS = (
    Perturbation("expert", 0.0),
    Perturbation("iid_0.02", 0.02),
    Perturbation("iid_0.05", 0.05),
    Perturbation("iid_0.08", 0.08),
    Perturbation("chunk16_0.05", 0.05, chunk=16),
)


@dataclass
class CellResult:
    """Per-episode outcomes of one cell on one task."""

    task: str
    perturbation: Perturbation
    seeds: list[int] = field(default_factory=list)
    outcomes: list[dict[str, bool]] = field(default_factory=list)
    squared_displacement_m2: float = 0.0
    steps: int = 0

    def successes(self, subtask: str) -> int:
        return sum(outcome[subtask] for outcome in self.outcomes)

    def complete(self) -> int:
        """Episodes in which every sub-task succeeded."""
        return sum(all(outcome.values()) for outcome in self.outcomes)

    @property
    def rms_tool_mm(self) -> float:
        """RMS tcp displacement (mm) the noise commanded, over every step of the cell."""
        return 1e3 * float(np.sqrt(self.squared_displacement_m2 / max(self.steps, 1)))


def action_scale(
    env: WorkCellEnv, seeds: Iterable[int] = SCALE_SEEDS, floor: float = SCALE_FLOOR
) -> np.ndarray:
    """float64[6]: one normalised unit of each joint target (rad), from expert demonstrations,
    at least `floor` rad."""
    actions = np.concatenate([run_expert(env.task_spec.name, s, env=env).action for s in seeds])
    q01, q99 = np.quantile(actions[:, :6].astype(np.float64), [0.01, 0.99], axis=0)
    return np.maximum((q99 - q01) / 2, floor)


def perturbed_episode(
    env: WorkCellEnv, seed: int, perturbation: Perturbation, scale: np.ndarray
) -> tuple[dict[str, bool], float, int]:
    """Run the expert from `seed` with its joint targets perturbed.

    Returns:
        sub-task name → success at the episode's end, the sum over steps of the squared tcp
        displacement (m²), and the number of steps.
    """
    noise = JointNoise(
        perturbation.sigma, scale, np.random.default_rng(seed), hold=perturbation.chunk
    )
    _, info = env.reset(seed=seed)
    squared, steps = 0.0, 0
    while True:
        clean = env.expert_action().astype(np.float64)
        action = noise(clean)
        if perturbation.sigma > 0:
            perturbed_tcp, clean_tcp = tcp_position(np.stack([action[:6], clean[:6]]))
            delta = perturbed_tcp - clean_tcp
            squared += float(delta @ delta)
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    return {k: bool(v) for k, v in info[INFO_SUBTASK_SUCCESS].items()}, squared, steps


def run_cell(
    env: WorkCellEnv, perturbation: Perturbation, seeds: Sequence[int], scale: np.ndarray
) -> CellResult:
    """Every seed of one cell on the env's task."""
    result = CellResult(env.task_spec.name, perturbation)
    for seed in seeds:
        outcome, squared, steps = perturbed_episode(env, seed, perturbation, scale)
        result.seeds.append(int(seed))
        result.outcomes.append(outcome)
        result.squared_displacement_m2 += squared
        result.steps += steps
    return result


def sweep_seeds(count: int, first: int = SWEEP_FIRST_SEED) -> list[int]:
    if count < 1:
        raise InvalidValueError(f"the sweep needs at least one seed per cell, got {count}")
    return list(range(first, first + count))
