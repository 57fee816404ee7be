"""Where a picked object sits in the hand: the cloud seen before the pick, carried by the hand, registered
onto the cloud seen after it.

A plan carries a picked object rigidly from the grasp it planned: the object's cloud before the pick,
moved by ``T_world_ee_now @ inv(T_world_ee_grasp)``, is where the plan believes it is. Closing the fingers
moves it: the two fingers close independently, the first to touch pushes the object along the closing
axis until the second meets it, and a grasp the adaptation placed a few millimetres off the middle of
the part ends with the part in the middle -- or the object turns about the fingers. A peg's clearance in
its hole is 5 mm, so a few millimetres in the hand decide an insertion.

:func:`register_in_hand` registers the carried cloud onto the cloud seen now (local ICP, SE(3),
:func:`~nodtamp.perception.registration.register_local`) and says how far the registration moves it
(median and largest displacement of its points) and how much better it fits (truncated two-way Chamfer
distance, before and after). The registration is believed only where it fits clearly better: a mug's body
is a surface of revolution seen from one side, and a correction of a millimetre or two about its axis
fits no better than none (measured, see :data:`MIN_GAIN`). Points are world-frame ``(N, 3)`` metres;
poses ``(4, 4)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.perception.registration import chamfer_distance, register_local

__all__ = ["CHAMFER_CAP_M", "MIN_GAIN", "InHandFit", "register_in_hand"]

# Truncation of the per-point distances of the fit's Chamfer distance: a finger hiding part of the object
# in one view and not the other must not dominate it.
CHAMFER_CAP_M = 0.005
# A registration is believed when it lowers the Chamfer distance by at least this fraction. Measured on
# development scenes against the simulator's truth (python -m nodtamp.bench.in_hand; a frame lying on the
# table, 8 picks; mugs, 10 picks): the frames had moved 0.7-4.5 mm in the hand (largest point
# displacement), the fit lowered the distance by 4.5-33 % -- 17 and 33 % on the two over 3 mm -- and the
# believed fits put the cloud within 1.0 mm of the truth; on the mugs the fits lowered it by at most 6.4 %,
# those that would have moved a mug that had not moved by 1-3 mm by at most 0, except one mug that had
# swung about its handle by 20 cm, which a local fit cannot follow (believed at 15 %, still 14 cm off).
MIN_GAIN = 0.08


@dataclass(frozen=True)
class InHandFit:
    """The held object's registration in the hand.

    ``T_correction`` (4, 4, world): moves the carried cloud (where the plan believes the object) onto the
    one seen now (identity when not ``believed``); ``shift_median_m`` / ``shift_max_m``: how far it moves
    the carried cloud's points; ``chamfer_before_m`` / ``chamfer_after_m``: the truncated two-way Chamfer
    distance of the carried cloud (before / after the correction) to the seen one; ``believed``: the
    registration converged and fits at least :data:`MIN_GAIN` better; ``n_pairs``: ICP pairs of its last
    step (0 when it found too few)."""

    T_correction: np.ndarray
    shift_median_m: float
    shift_max_m: float
    chamfer_before_m: float
    chamfer_after_m: float
    believed: bool
    n_pairs: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "shift_median_m": round(self.shift_median_m, 5),
            "shift_max_m": round(self.shift_max_m, 5),
            "chamfer_before_m": round(self.chamfer_before_m, 5),
            "chamfer_after_m": round(self.chamfer_after_m, 5),
            "believed": self.believed,
            "n_pairs": self.n_pairs,
        }


def _points(name: str, cloud: Any) -> np.ndarray:
    pts = np.asarray(getattr(cloud, "points", cloud), dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InvalidInputError(name, f"points of shape {pts.shape}", "a non-empty, finite (N, 3) point cloud")
    return pts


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
    before = _points("cloud before the pick", cloud_before)
    now = _points("cloud in the hand", cloud_now)
    T_carry = _pose("T_world_ee_now", T_world_ee_now) @ np.linalg.inv(_pose("T_world_ee_grasp", T_world_ee_grasp))
    carried = before @ T_carry[:3, :3].T + T_carry[:3, 3]
    centre = carried.mean(axis=0)
    radius = float(np.linalg.norm(carried - centre, axis=1).max()) + 0.02
    chamfer_before = chamfer_distance(carried, now, CHAMFER_CAP_M)
    res = register_local(carried, now, centre, radius, dof="se3", grid_m=0.0)
    if res is None:
        fit = InHandFit(np.eye(4), 0.0, 0.0, chamfer_before, chamfer_before, False, 0)
        return fit, carried
    T, _, n_pairs = res
    moved = carried @ T[:3, :3].T + T[:3, 3]
    shift = np.linalg.norm(moved - carried, axis=1)
    chamfer_after = chamfer_distance(moved, now, CHAMFER_CAP_M)
    believed = chamfer_after <= (1.0 - MIN_GAIN) * chamfer_before
    fit = InHandFit(
        T if believed else np.eye(4),
        float(np.median(shift)),
        float(shift.max()),
        chamfer_before,
        chamfer_after,
        bool(believed),
        int(n_pairs),
    )
    return fit, (moved if believed else carried)
