"""Time parametrisation of joint paths (nodtamp.planning.motion.timing)."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.backend import JointPath
from nodtamp.errors import InvalidInputError
from nodtamp.planning.motion.records import interpolate_path
from nodtamp.planning.motion.timing import to_joint_path
from nodtamp.sim.kinematics import HOME_JOINTS


def test_to_joint_path_limits_speed_and_starts_and_stops_smoothly():
    path = np.array([HOME_JOINTS, HOME_JOINTS + [0.6, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0], HOME_JOINTS + 0.2])
    jp = to_joint_path(path, max_joint_speed_rad_s=0.8, control_hz=20.0, max_joint_accel_rad_s2=2.0)
    assert isinstance(jp, JointPath)
    q = jp.positions
    np.testing.assert_array_equal(q[0], path[0])
    np.testing.assert_array_equal(q[-1], path[-1])
    step = np.abs(np.diff(q, axis=0)).max(axis=1)
    assert step.max() <= 0.8 / 20 + 1e-9
    assert step[0] < 0.2 * step.max() and step[-1] < 0.2 * step.max()  # smooth start and stop
    # Along one segment the joint acceleration stays within the bound.
    line = to_joint_path(path[:2], 0.8, 20.0, max_joint_accel_rad_s2=2.0).positions
    accel = np.abs(np.diff(line, n=2, axis=0)).max(axis=1) * 20 * 20
    assert accel.max() <= 2.0 * 1.05
    assert np.abs(np.diff(line, axis=0)).max(axis=1).max() == pytest.approx(0.8 / 20, rel=1e-6)  # cruises
    # Every waypoint lies on the path (near a segment), in order.
    dense = interpolate_path(path, 0.001)
    assert np.min(np.linalg.norm(q[:, None] - dense[None], axis=2), axis=1).max() < 2e-3
    # A zero-length path stays put; a short one never reaches full speed.
    assert len(to_joint_path(path[:1])) == 1
    short = to_joint_path(np.stack([HOME_JOINTS, HOME_JOINTS + 0.01]), 1.0)
    np.testing.assert_array_equal(short.positions[-1], HOME_JOINTS + 0.01)
    with pytest.raises(InvalidInputError, match="max_joint_speed"):
        to_joint_path(path, 0.0)
    with pytest.raises(InvalidInputError, match="shape"):
        to_joint_path(path[:, :6])
