"""Forward kinematics of the arm (`selvla.sim.kinematics`) against the arm's geometry."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim import robot
from selvla.sim.kinematics import tcp_position

SHOULDER_Z = 0.18
"""Height of the shoulder axis: base link 0.08 m + link 2 at 0.1 m (`robot.robot_xml`)."""
UPPER_ARM, FOREARM, WRIST_TO_TCP = 0.38, 0.32 + 0.03, 0.06 + 0.1


def _planar(q: np.ndarray) -> np.ndarray:
    """The tcp written out: shoulder, elbow and wrist pitch about y, base yaw about z; the two
    rolls (j4, j6) left at 0 spin links about their own axes."""
    pitch = np.cumsum([q[1], q[2], q[4]])
    reach = (
        UPPER_ARM * np.sin(pitch[0]) + FOREARM * np.sin(pitch[1]) + WRIST_TO_TCP * np.sin(pitch[2])
    )
    height = (
        UPPER_ARM * np.cos(pitch[0]) + FOREARM * np.cos(pitch[1]) + WRIST_TO_TCP * np.cos(pitch[2])
    )
    return np.array([reach * np.cos(q[0]), reach * np.sin(q[0]), SHOULDER_Z + height])


def test_tcp_of_known_joint_vectors_matches_the_arms_geometry():
    rng = np.random.default_rng(0)
    poses = [robot.HOME_QPOS, np.zeros(6)]
    poses += [np.array([a, b, c, 0.0, d, 0.0]) for a, b, c, d in rng.uniform(-1.5, 1.5, (5, 4))]
    for q in poses:
        np.testing.assert_allclose(tcp_position(q), _planar(q), atol=1e-9)
    # Straight up: every link along z.
    np.testing.assert_allclose(
        tcp_position(np.zeros(6)), [0, 0, SHOULDER_Z + UPPER_ARM + FOREARM + WRIST_TO_TCP]
    )


def test_tcp_takes_batches_and_ignores_the_gripper():
    q = np.stack([robot.HOME_QPOS, np.zeros(6)])
    with_gripper = np.concatenate([q, [[0.0], [1.0]]], axis=-1)
    batched = tcp_position(np.broadcast_to(with_gripper, (3, 2, 7)))
    assert batched.shape == (3, 2, 3)
    np.testing.assert_allclose(batched[1], tcp_position(q))
    with pytest.raises(InvalidValueError, match=r"\[\.\.\., 6\]"):
        tcp_position(np.zeros(5))
