"""One recorded episode: the hand-off between the simulator (or a real robot) and the datasets.

The simulator's experts produce it; `selvla.data` writes and reads it. Neither side needs to know
how the other works.
"""

from dataclasses import dataclass, field

import numpy as np

from selvla.core.constants import ACTION_DIM, PHASES, ROUTED_VIEWS, STATE_DIM
from selvla.core.errors import InvalidValueError


@dataclass
class Episode:
    """T synchronised frames of one demonstration.

    Attributes:
        task: task name, e.g. "battery_sorting".
        prompt: the natural-language instruction.
        seed: the seed that generated the layout (-1 for real data).
        images: view → (T, H, W, 3) uint8.
        state: (T, STATE_DIM) float32, 6 joint angles + gripper.
        action: (T, ACTION_DIM) float32, 6 target joint angles + gripper command.
        phase: (T,) int64 indices into `selvla.core.constants.PHASES`.
        camera_labels: label source → (T, len(ROUTED_VIEWS)) float32 in {0, 1}.
        success: sub-task name → whether the episode achieved it.
        privileged: (T, 1) float32, the task's hidden variable (0 or 1) per frame, or None.
            Recorded by the simulator for the skill ceiling only (`OBS_PRIVILEGED`); real
            data has none.
    """

    task: str
    prompt: str
    seed: int
    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    phase: np.ndarray
    camera_labels: dict[str, np.ndarray] = field(default_factory=dict)
    success: dict[str, bool] = field(default_factory=dict)
    privileged: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.state)

    def validate(self) -> None:
        """Raise `InvalidValueError` naming the first field whose shape or dtype is wrong."""
        n = len(self.state)
        expect = {
            "state": (self.state, (n, STATE_DIM), np.float32),
            "action": (self.action, (n, ACTION_DIM), np.float32),
            "phase": (self.phase, (n,), np.int64),
        }
        if self.privileged is not None:
            expect["privileged"] = (self.privileged, (n, 1), np.float32)
        for source, labels in self.camera_labels.items():
            expect[f"camera_labels[{source!r}]"] = (labels, (n, len(ROUTED_VIEWS)), np.float32)
        for name, (array, shape, dtype) in expect.items():
            if array.shape != shape or array.dtype != dtype:
                raise InvalidValueError(
                    f"episode {name}: expected {dtype.__name__}{list(shape)}, "
                    f"got {array.dtype}{list(array.shape)}"
                )
        for view, frames in self.images.items():
            if frames.ndim != 4 or frames.shape[0] != n or frames.shape[3] != 3:
                raise InvalidValueError(
                    f"episode images[{view!r}]: expected uint8[{n}, H, W, 3], "
                    f"got {frames.dtype}{list(frames.shape)}"
                )
            if frames.dtype != np.uint8:
                raise InvalidValueError(
                    f"episode images[{view!r}]: expected uint8, got {frames.dtype}"
                )
        if self.privileged is not None and not np.isin(self.privileged, (0.0, 1.0)).all():
            raise InvalidValueError("episode privileged: the hidden variable must be 0 or 1")
        if n and (self.phase.min() < 0 or self.phase.max() >= len(PHASES)):
            raise InvalidValueError(f"episode phase: indices must lie in [0, {len(PHASES)})")
