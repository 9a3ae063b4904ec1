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

VIEWS = ("wrist", "external", "thermal", "tactile")
"""Every camera the work cell provides, anchor first."""

ANCHOR_VIEW = "wrist"
"""Always on; the router reads it (paper III-B)."""

ROUTED_VIEWS = ("external", "thermal", "tactile")
"""The K-1 views the router weights, in the order of `annotation.cameras.<source>`."""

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


def image_key(view: str) -> str:
    """Feature name of a camera view: `observation.images.<view>`."""
    return OBS_IMAGE_PREFIX + view


def image_mask_key(view: str) -> str:
    """Batch key of a view's availability mask (bool, False = sensor missing)."""
    return OBS_IMAGE_MASK_PREFIX + view


def camera_label_key(source: str) -> str:
    """Feature name of a label source: `annotation.cameras.<source>`."""
    return CAMERA_LABEL_PREFIX + source
