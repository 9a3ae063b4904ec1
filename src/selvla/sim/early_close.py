"""`EarlyClose`: an actor that closes the gripper too early, so that demonstrations show recovery.

The policies' failures are grasps on nothing, never retried (`results/grasps_privileged.md`):
the fingers close beside or above the object, and from there the policy carries on as if it
held it. No clean demonstration ever shows a gripper closed on nothing, so nothing teaches what
to do there. `EarlyClose` produces those states on purpose. On the first move onto each grasp,
with probability `probability`, once the tool comes within a height drawn from `HEIGHT_M` of
the move's goal, it stops the arm where it is and closes the gripper for `HOLD_STEPS`, then
hands the arm back to the expert, which plans afresh from where the tool is.

It is an `Actor` of `run_expert`: the env executes what it returns while the episode records
the recovering expert's labels, which throughout say "open and go down to the object" (the
expert never leaves the move onto the grasp while the tool stands above it). So the data show,
beside the clean grasps, the states a premature close leads to and the way out of them: open,
descend, grasp. Like DART, it moves the states and keeps the labels the expert's; unlike
DART's small iid noise, it moves them where the policies actually fail.

Measured on the skill ceiling (docs/competence.md, "Recovery demonstrations make the
ceiling worse"): trained on such data the policy closes higher above the objects and misses
more grasps, and still does not retry; the recipe does not use it.

Heights: the fingers close clear of the object. Closing lower pushed batteries off their place
in the measurements that chose `HEIGHT_M` (10 layouts per task): 3-5 cm above the goal, no
battery episode succeeded; 4-8 cm, 4 of 10; 6-10 cm, 10 of 10 on every task.
"""

from typing import Any

import numpy as np

from selvla.core.constants import ENV_OBS_AGENT_POS
from selvla.core.errors import InvalidValueError
from selvla.sim import robot
from selvla.sim.env import WorkCellEnv
from selvla.sim.recovering_expert import RecoveringExpert

HEIGHT_M = (0.06, 0.10)
"""The early close happens once the tool is this close (m, drawn uniformly per grasp) to the
goal of the move onto the grasp."""

HOLD_STEPS = 15
"""Control steps (1 s) the arm stands still with the gripper closed before the expert takes
over again."""


class EarlyClose:
    """`actor(observation, expert_action) -> executed action` for `run_expert`.

    Args:
        env: the env the episode runs in; its expert must be the recovering one
            (`WorkCellEnv(expert="recovering")`), which can label the states this leads to.
        probability: chance that the first grasp of each object is preceded by an early
            close; later grasps of the same object (after any recovery) never are.
        rng: draws which grasps and at what height; the caller seeds it per episode.
    """

    def __init__(self, env: WorkCellEnv, probability: float, rng: np.random.Generator) -> None:
        if not 0 <= probability <= 1:
            raise InvalidValueError(f"early-close probability {probability!r}: expected [0, 1]")
        expert = env.expert
        if not isinstance(expert, RecoveringExpert):
            raise InvalidValueError(
                "an early close needs the recovering expert to label what follows: build the "
                "env with expert='recovering'"
            )
        self.env, self.expert = env, expert
        self.probability, self.rng = float(probability), rng
        self._decided: dict[int, float | None] = {}  # move's stage index → height, None: none
        self._held: np.ndarray | None = None
        self._left = 0

    def __call__(self, observation: dict[str, Any], expert_action: np.ndarray) -> np.ndarray:
        """float64[7]: the expert's action, or the arm held still with the gripper closed."""
        if self._left > 0:
            return self._hold()
        height = self._height_here()
        if height is not None and self.expert.k > 0 and self._distance_to_goal() < height:
            self._decided[self.expert.index] = None  # done: the retry is the expert's own
            arm = np.asarray(observation[ENV_OBS_AGENT_POS][:6], dtype=np.float64)
            self._held = np.concatenate([arm, [1.0]])  # 6 joints, then GRIPPER closed
            self._left = HOLD_STEPS
            return self._hold()
        return np.asarray(expert_action, dtype=np.float64)

    def _distance_to_goal(self) -> float:
        """Distance (m) of the tool from the goal of the expert's current move."""
        tcp = self.env.data.site(robot.TCP_SITE).xpos
        return float(np.linalg.norm(tcp - self.expert.goal_pos))

    def _hold(self) -> np.ndarray:
        """The held action; on the last step of the hold the expert plans from the tool."""
        assert self._held is not None
        self._left -= 1
        if self._left == 0:
            self.expert.plan_from_tool(self.env.model, self.env.data)
        return self._held.copy()

    def _height_here(self) -> float | None:
        """The early-close height of the current stage if it is a move onto a grasp chosen for
        one (drawn on its first step), else None."""
        if not self.expert.moving_onto_grasp:
            return None
        index = self.expert.index
        if index not in self._decided:
            chosen = self.rng.random() < self.probability
            self._decided[index] = float(self.rng.uniform(*HEIGHT_M)) if chosen else None
        return self._decided[index]
