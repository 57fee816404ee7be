"""Where a picked object sits in the hand: the cloud seen before the pick, carried by the hand, registered
onto the cloud seen after it.

A plan carries a picked object rigidly from the grasp it planned: the object's cloud before the pick,
moved by ``T_world_ee_now @ inv(T_world_ee_grasp)``, is where the plan believes it is. Closing the fingers
moves it: the two fingers close independently, the first to touch pushes the object along the closing
axis until the second meets it, and a grasp the adaptation placed a few millimetres off the middle of
the part ends with the part in the middle -- or the object turns about the fingers. A peg's clearance in
its hole is 5 mm, so a few millimetres in the hand decide an insertion.

:func:`register_in_hand` registers the carried cloud onto the cloud seen now
(:func:`~nodtamp.perception.belief_fit.register_belief`: local ICP, believed only where it fits clearly
better). Points are world-frame ``(N, 3)`` metres; poses ``(4, 4)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.perception.belief_fit import CHAMFER_CAP_M, MIN_GAIN, BeliefFit, cloud_points, register_belief

__all__ = ["CHAMFER_CAP_M", "MIN_GAIN", "InHandFit", "register_in_hand"]

InHandFit = BeliefFit
"""The held object's registration in the hand (a :class:`~nodtamp.perception.belief_fit.BeliefFit`)."""


def _pose(name: str, T: Any) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidInputError(name, f"array of shape {T.shape}", "a finite (4, 4) pose")
    return T


def register_in_hand(
    cloud_before: Any, T_world_ee_grasp: Any, T_world_ee_now: Any, cloud_now: Any
) -> tuple[InHandFit, np.ndarray]:
    """Register the object's cloud seen before the pick (``cloud_before``, (N, 3) or a PointCloud), carried
    from the planned grasp ``T_world_ee_grasp`` to the hand now ``T_world_ee_now``, onto ``cloud_now`` (its
    cloud seen now, in the hand). Returns the :class:`InHandFit` and the carried cloud (N, 3) with the
    correction applied (the carried cloud itself where the fit is not believed)."""
    before = cloud_points("cloud before the pick", cloud_before)
    cloud_points("cloud in the hand", cloud_now)
    T_carry = _pose("T_world_ee_now", T_world_ee_now) @ np.linalg.inv(_pose("T_world_ee_grasp", T_world_ee_grasp))
    carried = before @ T_carry[:3, :3].T + T_carry[:3, 3]
    return register_belief(carried, cloud_now, "carried cloud")
