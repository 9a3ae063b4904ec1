"""The one batch contract: views, feature names and robot dimensions.

Feature names follow LeRobot. No other module spells a feature name as a string literal; it
calls the helpers below instead.
"""

FPS = 15
"""Control and recording rate in Hz (paper IV-A)."""

STATE_DIM = 7
"""6 joint angles + gripper."""

ACTION_DIM = 7
"""6 target joint angles + gripper command."""

GRIPPER = 6
"""Index of the gripper in the state and the action, after the 6 joints: the binary command
(0 open, 1 closed) in the state, the command in the action."""
GRIPPER_THRESHOLD = 0.5
"""A gripper command at or above this closes the gripper, below it opens it."""

VIEWS = ("wrist", "external", "thermal", "tactile")
"""Every camera the work cell provides, anchor first."""

ANCHOR_VIEW = "wrist"
"""Always on; the router reads it (paper III-B)."""

ROUTED_VIEWS = ("external", "thermal", "tactile")
"""The K-1 views the router weights, in the order of `annotation.cameras.<source>`."""

TACTILE_VIEW = "tactile"
"""The fingertip sensor's view: its image rows run along the finger (`selvla.sim.tactile`)."""

PHASES = (
    "approaching",
    "adjusting",
    "grasping",
    "lifting",
    "transporting",
    "placing",
    "releasing",
    "rotating",
    "pressing",
)
"""Global phase vocabulary; `annotation.phase` is an index into it, whatever the task."""

LABEL_SOURCES = ("oracle", "vlm", "noisy")
"""Label sources SelVLA writes; a dataset may carry any other name too."""

OBS_IMAGE_PREFIX = "observation.images."
OBS_IMAGE_MASK_PREFIX = "observation.image_mask."
OBS_STATE = "observation.state"
OBS_PRIVILEGED = "observation.privileged"
"""float32[1]: the task's hidden variable (0 or 1: which battery is hot, which wire is thick,
which valve's hose is hot), recorded from the simulator for the skill ceiling only (the
`privileged` preset: what perfect perception would give). Never a real sensor; no policy that is
to be compared with the study's may read it."""
OBS_PREVIOUS_ACTION = "observation.previous_action"
"""float32[7]: the action executed at the previous control step; at an episode's first step, the
state (the robot holding still). Not stored in datasets: the loader derives it from the actions,
the closed loop from what it executed. Read only by a policy with `previous_action`."""
ACTION = "action"
ACTION_IS_PAD = "action_is_pad"
TASK = "task"
TASK_INDEX = "task_index"
PHASE = "annotation.phase"
CAMERA_LABEL_PREFIX = "annotation.cameras."
CAMERA_LABELS = "annotation.cameras"
"""Batch key of the labels of whichever source the loader was asked for."""

EPISODE_INDEX = "episode_index"
FRAME_INDEX = "frame_index"
TIMESTAMP = "timestamp"
INDEX = "index"

# --- Env observation and info keys ---------------------------------------------------------------
# The sim env's own dicts, named as LeRobot's gym-aloha names them; the batch contract above is
# what the loader and the rollout build from them.

ENV_OBS_PIXELS = "pixels"
"""Observation key of the rendered views: view → uint8[S, S, 3]."""

ENV_OBS_AGENT_POS = "agent_pos"
"""Observation key of the robot state: float32[STATE_DIM], 6 joint angles + gripper command."""

INFO_TASK = "task"
"""Info key of the task's prompt (str)."""

INFO_PHASE = "phase"
"""Info key of the current phase's name, one of `PHASES`."""

INFO_PHASE_INDEX = "phase_index"
"""Info key of the current phase as an index into `PHASES` (int)."""

INFO_STAGE_INDEX = "stage_index"
"""Info key of the scripted expert's stage index within the task (int)."""

INFO_ORACLE_CAMERAS = "oracle_cameras"
"""Info key of the oracle camera labels of the phase: float32[K-1] in `ROUTED_VIEWS` order."""

INFO_HIDDEN_VALUE = "hidden_value"
"""Info key of the episode's hidden variable, 0 or 1 (int); privileged, for diagnostics."""

INFO_PRIVILEGED_SIGNAL = "privileged_signal"
"""Info key of the hidden variable as a perfect sensor reports it at this step, 0 or 1 (int;
`Task.privileged_signal`); privileged: it feeds `OBS_PRIVILEGED` and nothing else."""

INFO_SUBTASK_SUCCESS = "subtask_success"
"""Info key of sub-task success: {sub-task name: bool}."""

INFO_IS_SUCCESS = "is_success"
"""Info key of whole-task success: every sub-task succeeded (bool)."""

INFO_PHYSICS_DIVERGED = "physics_diverged"
"""Info key present (True) only on the step where the physics diverged; the step truncates."""

INFO_WORLD_PHASE = "world_phase"
"""Info key of the phase read from the world state (`selvla.sim.world_phase`), one of `PHASES`:
what closed-loop router agreement is scored against. `INFO_PHASE` is the expert's annotation."""

INFO_WORLD_PHASE_INDEX = "world_phase_index"
"""Info key of `INFO_WORLD_PHASE` as an index into `PHASES` (int)."""

INFO_WORLD_ORACLE_CAMERAS = "world_oracle_cameras"
"""Info key of the oracle camera labels of `INFO_WORLD_PHASE`: float32[K-1] in `ROUTED_VIEWS`
order."""

INFO_GRIPPER_CLOSED = "gripper_closed"
"""Info key of the step's binary gripper command (bool): closed."""

INFO_GRIPPING = "gripping"
"""Info key (bool): both fingers touch an object the task's workflow grasps (`Task.gripping`).
With `INFO_GRIPPER_CLOSED` it tells a grasp that holds from one that closed on nothing."""

INFO_GRASP_OFFSET = "grasp_offset"
"""Info key (float64[4], `GRASP_OFFSET`): the tool centre point against the nearest grasp of the
task's plan (`selvla.sim.grasp_offset`); at the step a close begins, how a grasp hit or missed."""

GRASP_OFFSET = ("along_mm", "across_mm", "up_mm", "yaw_deg")
"""The entries of `INFO_GRASP_OFFSET`: along and across the fingers' closing axis and up (mm),
and the tool's yaw error modulo a half turn (degrees)."""

INFO_PROGRESS = "progress"
"""Info key of the task's progress measures ({name: float}, `Task.progress`; empty for a task
without any): how far the world got towards what a sub-task checks (the valve's angle, the
button's depth), so that an evaluation can say how close a failed episode came."""

INFO_PLACES = "places"
"""Info key of where the object of each pick-and-place sub-task is now ({sub-task: one of
`PLACES`}, `Task.places`; empty for a task without any): at an episode's end it tells a failed
sub-task whose object went to the other object's destination (the decision) from one dropped or
still held (the skill)."""

PLACES = ("target", "other_target", "held", "elsewhere")
"""The values of `INFO_PLACES`: inside the sub-task's destination, inside the other object's
destination, touched by a finger, anywhere else."""

ENV_IDS = {
    "battery_sorting": "selvla/BatterySorting-v0",
    "wire_selection": "selvla/WireSelection-v0",
    "valve_operation": "selvla/ValveOperation-v0",
}
"""Gymnasium id of each sim task; `import selvla` registers them (gym-aloha's convention)."""


def image_key(view: str) -> str:
    """Feature name of a camera view: `observation.images.<view>`."""
    return OBS_IMAGE_PREFIX + view


def image_mask_key(view: str) -> str:
    """Batch key of a view's availability mask (bool, False = sensor missing)."""
    return OBS_IMAGE_MASK_PREFIX + view


def camera_label_key(source: str) -> str:
    """Feature name of a label source: `annotation.cameras.<source>`."""
    return CAMERA_LABEL_PREFIX + source
