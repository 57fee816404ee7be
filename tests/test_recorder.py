"""The demo recorder: one row per control step, contacts and the initial clouds, detaching on stop."""

from __future__ import annotations

import numpy as np

from nodtamp.backend import GripperCommand
from nodtamp.geometry import make_pose
from nodtamp.shapes import get_family
from nodtamp.sim import PyBulletBackend
from nodtamp.skills.demo import RecordedSteps
from nodtamp.tasks.recorder import DemoRecorder


def test_recorder_rows_and_clouds():
    with PyBulletBackend(settle_s=0.0) as b:
        b.world.add_object(get_family("mug").demo_instance(), make_pose(None, [0.55, 0.1, 0.0]), name="mug")
        b.world.settle()
        rec = DemoRecorder(b, n_points=500, rng=3)
        rec.start()
        n0 = b.controller.step_index
        out = b.execute([GripperCommand(True, 40.0, 0.5)])
        steps = rec.stop()
        assert out.completed and rec._on_step not in b.controller.callbacks
        b.execute([GripperCommand(False, 40.0, 0.2)])  # not recorded any more
    n = b.controller.step_index - n0
    assert isinstance(steps, RecordedSteps) and len(steps) > 1
    T = len(steps)
    assert steps.object_names == ("mug",)
    assert steps.T_world_ee.shape == steps.T_world_ee_command.shape == (T, 4, 4)
    assert steps.joint_positions.shape == steps.joint_targets.shape == (T, 7)
    assert steps.finger_contacts.shape == (T, 1, 2) and steps.object_contacts.shape == (T, 1, 1)
    assert steps.T_world_obj.shape == (T, 1, 4, 4) and steps.held_object.dtype == np.int64
    assert not steps.gripper_closed[0] and steps.gripper_closed[-1]
    assert steps.table_contacts[:, 0].all() and (steps.held_object == -1).all()  # closed on air
    assert np.all(np.diff(steps.time_s) > 0)
    assert steps.clouds["mug"].points.shape == (500, 3) and steps.clouds["mug"].category == "mug"
    assert n > T - 1  # the second command ran after stop
