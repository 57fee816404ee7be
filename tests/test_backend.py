"""The observe/execute protocol records: validation and the Backend protocol."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.backend import (
    Backend,
    CameraFrame,
    EESetpoints,
    GripperCommand,
    JointPath,
    Observation,
    Outcome,
    StepReport,
)
from nodtamp.errors import InvalidInputError


def _frame(h: int = 4, w: int = 5) -> CameraFrame:
    return CameraFrame(
        np.zeros((h, w, 3), np.uint8),
        np.ones((h, w), np.float32),
        np.full((h, w), -1),
        np.eye(3),
        np.eye(4),
        "cam",
    )


def test_camera_frame_is_read_only_and_checks_shapes():
    f = _frame()
    assert f.shape == (4, 5)
    assert f.segmentation.dtype == np.int32
    with pytest.raises(ValueError):
        f.depth[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="CameraFrame.depth"):
        CameraFrame(np.zeros((4, 5, 3), np.uint8), np.ones((3, 5)), np.zeros((4, 5)), np.eye(3), np.eye(4))
    with pytest.raises(InvalidInputError, match="T_world_camera"):
        CameraFrame(
            np.zeros((4, 5, 3), np.uint8), np.ones((4, 5)), np.zeros((4, 5)), np.eye(3), 2 * np.eye(4)
        )


def test_observation_normalises_masks():
    obs = Observation((_frame(),), {"mug": 3, "bin": [4, 5]}, np.zeros(7), 0.08, np.eye(4), {"mug": "mug"})
    assert obs.masks == {"mug": (3,), "bin": (4, 5)}
    with pytest.raises(InvalidInputError, match="joint_positions"):
        Observation((_frame(),), {}, np.zeros(6), 0.08, np.eye(4))
    with pytest.raises(InvalidInputError, match="frames"):
        Observation(("not a frame",), {}, np.zeros(7), 0.08, np.eye(4))


def test_steps_validate_inputs():
    assert len(EESetpoints(np.eye(4))) == 1
    assert len(EESetpoints(np.stack([np.eye(4)] * 3))) == 3
    assert len(JointPath(np.zeros((2, 7)))) == 2
    with pytest.raises(InvalidInputError, match="JointPath"):
        JointPath(np.zeros((2, 6)))
    with pytest.raises(InvalidInputError, match="EESetpoints"):
        EESetpoints(np.zeros((2, 3, 3)))
    with pytest.raises(InvalidInputError, match="force_n"):
        GripperCommand(True, force_n=-1.0)
    with pytest.raises(InvalidInputError, match="close"):
        GripperCommand("yes")  # type: ignore[arg-type]


def test_outcome_completed():
    ok = StepReport("ee_setpoints", True, np.zeros(3), np.zeros(3))
    bad = StepReport("ee_setpoints", False, np.zeros(1), np.zeros(1), "unreachable")
    assert Outcome(True, steps=(ok,)).completed
    assert not Outcome(False, steps=(ok, bad)).completed
    assert bad.max_position_error_m == 0.0


def test_pybullet_backend_satisfies_protocol():
    from nodtamp.sim import PyBulletBackend

    with PyBulletBackend() as b:
        assert isinstance(b, Backend)
        obs = b.observe()
        assert len(obs.frames) == 4 and obs.joint_positions.shape == (7,)
        assert obs.frames[0].depth.dtype == np.float32
        np.testing.assert_allclose(obs.T_world_ee, b.robot.T_world_ee(), atol=1e-9)
