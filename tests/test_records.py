"""Records of motion queries and joint paths (nodtamp.planning.motion.records)."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.planning.motion.records import (
    _NO_PATH,
    Attachment,
    CollisionPair,
    MotionResult,
    _describe,
    interpolate_path,
)
from nodtamp.sim.kinematics import HOME_JOINTS, T_HAND_TCP


def test_interpolate_path_subdivides_every_segment():
    path = np.stack([HOME_JOINTS, HOME_JOINTS + 0.1, HOME_JOINTS + [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3]])
    dense = interpolate_path(path, 0.02)
    assert np.linalg.norm(np.diff(dense, axis=0), axis=1).max() <= 0.02 + 1e-12
    np.testing.assert_array_equal(dense[0], path[0])
    np.testing.assert_array_equal(dense[-1], path[-1])
    assert any(np.allclose(q, path[1]) for q in dense)
    assert len(interpolate_path(path[:1])) == 1
    with pytest.raises(InvalidInputError, match="max_step_rad"):
        interpolate_path(path, 0.0)
    with pytest.raises(InvalidInputError, match="shape"):
        interpolate_path(path[:, :6])


def test_a_result_holds_a_read_only_path():
    res = MotionResult(True, [HOME_JOINTS, HOME_JOINTS + 0.1], 0.1, 3, "straight line", 0)
    assert res.path.shape == (2, 7) and not res.path.flags.writeable
    assert np.abs(np.diff(res.interpolated(0.01), axis=0)).max() <= 0.01 + 1e-12
    failed = MotionResult(False, _NO_PATH, 0.1, 3, "no path")
    assert failed.path.shape == (0, 7) and failed.interpolated().shape == (0, 7) and failed.goal_index == -1


def test_attachment_frames_and_collision_descriptions():
    T = np.eye(4)
    T[2, 3] = 0.1
    att = Attachment("mug_0", T)
    np.testing.assert_allclose(T_HAND_TCP @ att.T_ee_obj, T, atol=1e-12)
    assert not att.T_hand_obj.flags.writeable
    with pytest.raises(InvalidInputError, match="T_hand_obj"):
        Attachment("mug_0", np.eye(3))
    pairs = [CollisionPair("panda_hand", "bin", -0.004), CollisionPair("panda_link7", "panda_link2", 0.0)]
    assert str(pairs[0]) == "panda_hand-bin (-4.0 mm)"
    assert _describe(pairs) == "with bin: panda_hand-bin (-4.0 mm), panda_link7-panda_link2 (+0.0 mm)"
    assert _describe(pairs[1:]).startswith("with itself (self-collision)")
    assert _describe(pairs * 3, limit=2).endswith(", ...")
