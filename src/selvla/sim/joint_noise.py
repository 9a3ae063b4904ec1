"""`JointNoise`: Gaussian noise on the six joint targets of the expert's actions.

The noise is in normalised action units, the units a policy predicts in: one unit of joint i is
`scale[i]` rad (`selvla.sim.tolerance.action_scale`). The gripper command is never perturbed.
Two users: the tolerance sweep (how much error the work cell forgives) and DART-style collection
(the executed action is perturbed while the recorded label stays the expert's clean action, so
the demonstrations show the expert correcting from states a policy's error leads to).
"""

import numpy as np

from selvla.core.errors import InvalidValueError
from selvla.sim import robot


class JointNoise:
    """Perturbs one action per call; one draw is held for `hold` consecutive calls.

    Args:
        sigma: standard deviation per joint, in normalised action units.
        scale: float64[6], rad per normalised unit of each joint.
        rng: the noise's generator; the caller seeds it (per episode) for reproducibility.
        hold: calls one draw is held (1 = a fresh draw every step).
    """

    def __init__(
        self, sigma: float, scale: np.ndarray, rng: np.random.Generator, hold: int = 1
    ) -> None:
        if not sigma >= 0:
            raise InvalidValueError(f"joint noise sigma={sigma!r}: expected >= 0")
        if hold < 1:
            raise InvalidValueError(f"joint noise hold={hold!r}: expected an int >= 1")
        self.sigma, self.hold, self.rng = float(sigma), int(hold), rng
        self.scale = np.asarray(scale, dtype=np.float64).reshape(6)
        self._calls = 0
        self._offset = np.zeros(6)

    def __call__(self, clean: np.ndarray) -> np.ndarray:
        """float64[7]: `clean` (float[7], 6 joint targets + gripper) with the current offset on
        the joints, clipped to the joint ranges."""
        if self._calls % self.hold == 0:
            self._offset = self.rng.standard_normal(6) * self.sigma * self.scale
        self._calls += 1
        action = np.asarray(clean, dtype=np.float64).copy()
        low, high = robot.ARM_RANGES[:, 0], robot.ARM_RANGES[:, 1]
        action[:6] = np.clip(action[:6] + self._offset, low, high)
        return action
