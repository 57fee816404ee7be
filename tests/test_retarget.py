"""Moving a plan's set-points where an object is seen: the grasp a pick step closes at."""

from __future__ import annotations

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand, JointPath
from nodtamp.plan import PlanStep
from nodtamp.planning.refine import HALF_TURN_Z
from nodtamp.planning.retarget import grasp_set_point


def test_the_grasp_is_the_last_set_point_before_the_close_as_executed():
    """A pick the refinement took turned half a turn about its approach axis closes at the turned pose, not
    at the adapted one its record keeps."""

    class Adapted:
        T_world_ee = np.stack([np.eye(4)] * 3)

    adapted = Adapted()
    adapted.T_world_ee[:, :3, 3] = ((0.5, 0.0, 0.3), (0.5, 0.0, 0.2), (0.5, 0.0, 0.1))
    turned = adapted.T_world_ee @ HALF_TURN_Z
    approach = np.stack([np.eye(4)] * 2)
    lift = turned[-1:].copy()
    lift[0, 2, 3] += 0.12
    step = PlanStep("pick o", "p", adapted, (JointPath(np.zeros((2, 7))), EESetpoints(approach),
                                             EESetpoints(turned), GripperCommand(True), EESetpoints(lift)))
    np.testing.assert_allclose(grasp_set_point(step), turned[-1])
    assert not np.allclose(grasp_set_point(step), adapted.T_world_ee[-1])
