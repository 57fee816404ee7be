"""Where the plan believes an object is, checked against where it is seen: the believed cloud registered
onto the cloud seen now.

A plan moves its belief of an object's cloud rigidly: a picked object rides in the hand from the grasp
it planned, a released one stays where the plan let it go. What the object does meanwhile -- slides
between closing fingers, settles tilted in a stand -- the belief does not know; the cameras do.
:func:`register_belief` registers the believed cloud onto the cloud seen now (local ICP, SE(3),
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

__all__ = ["CHAMFER_CAP_M", "FACING_MIN_COS", "MIN_GAIN", "BeliefFit", "covisible", "register_belief"]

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
# Normals from this many nearest points; a point faces a camera where its normal is within ~45 deg of the
# ray (cosine above FACING_MIN_COS); fewer co-visible points than MIN_COVISIBLE on either side: whole clouds.
# Measured on a frame seen lying flat and again standing in its stand (python -m nodtamp.bench.placed_target
# --facing-min-cos C, 8 development scenes, median distance of the corrected cloud from the truth): 3.9 mm
# with a cosine of 0.2, 2.9 with 0.5, 1.5 with 0.7, 1.4 with 0.8, 4.3 with 0.9 (too few points left); the
# whole clouds 6.7 mm.
# Grazing points are where a depth camera's samples of the two views differ most.
NORMAL_NEIGHBOURS = 12
FACING_MIN_COS = 0.7
MIN_COVISIBLE = 50


@dataclass(frozen=True)
class BeliefFit:
    """The believed cloud's registration onto the one seen.

    ``T_correction`` (4, 4, world): moves the believed cloud onto the one seen now (identity when not
    ``believed``); ``shift_median_m`` / ``shift_max_m``: how far it moves the believed cloud's points;
    ``chamfer_before_m`` / ``chamfer_after_m``: the truncated two-way Chamfer distance of the believed
    cloud (before / after the correction) to the seen one; ``believed``: the registration converged and
    fits at least :data:`MIN_GAIN` better; ``n_pairs``: ICP pairs of its last step (0 when it found too
    few)."""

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


def cloud_points(name: str, cloud: Any) -> np.ndarray:
    """A non-empty, finite (N, 3) float array from a PointCloud or an array; else an error naming ``name``."""
    pts = np.asarray(getattr(cloud, "points", cloud), dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InvalidInputError(name, f"points of shape {pts.shape}", "a non-empty, finite (N, 3) point cloud")
    return pts


def _normals(points: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """(N, 3) unit normals of a surface sample (the least direction of each point's k nearest), unsigned."""
    from scipy.spatial import cKDTree

    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, _, Vt = np.linalg.svd(nb, full_matrices=False)
    return Vt[:, -1, :]


def _facing(points: np.ndarray, normals: np.ndarray, cameras: np.ndarray) -> np.ndarray:
    """(N,) the largest cosine between each point's normal and its rays to the ``cameras`` (C, 3)."""
    rays = cameras[None, :, :] - points[:, None, :]
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return np.einsum("nj,ncj->nc", normals, rays).max(axis=1)


def covisible(
    points: np.ndarray, saw_it: np.ndarray, sees_other: np.ndarray, min_cos: float = FACING_MIN_COS
) -> np.ndarray:
    """(N,) bool: the points of a cloud seen from the cameras at ``saw_it`` (C, 3) that face a camera at
    ``sees_other`` (C', 3) -- the part of the surface the other cloud, seen from there, can hold too. Each
    normal is turned toward the camera that saw its point (it faced one), then tested against the others
    (a cosine above ``min_cos``)."""
    n = _normals(points)
    flip = _facing(points, -n, saw_it) > _facing(points, n, saw_it)
    n[flip] *= -1.0
    return _facing(points, n, sees_other) > min_cos


def register_belief(
    believed: Any,
    seen: Any,
    what: str = "believed cloud",
    *,
    T_then_now: np.ndarray | None = None,
    cameras: np.ndarray | None = None,
    facing_min_cos: float = FACING_MIN_COS,
) -> tuple[BeliefFit, np.ndarray]:
    """Register ``believed`` ((N, 3) or a PointCloud: where the plan believes the object's surface is) onto
    ``seen`` (its cloud seen now). Returns the :class:`BeliefFit` and the believed cloud (N, 3) with the
    correction applied (the believed cloud itself where the fit is not believed).

    With ``cameras`` ((C, 3) world positions of the cameras, the same for both clouds) and ``T_then_now``
    (4, 4: how the plan moved the object since its believed cloud was seen, so that the believed cloud is
    the one seen then, moved by it): only the part of each cloud the other could hold is registered
    (:func:`covisible`, with ``facing_min_cos``). A part seen lying flat from above and again standing,
    from the side, shares only some of its surface between the two views; the rest would pull the fit
    toward the other view's side (a tube's top half onto its front half: most of its radius)."""
    carried = cloud_points(what, believed)
    now = cloud_points("cloud seen now", seen)
    src, tgt = carried, now
    if cameras is not None:
        cams = np.asarray(cameras, dtype=float).reshape(-1, 3)
        M = np.eye(4) if T_then_now is None else np.asarray(T_then_now, dtype=float)
        cams_then = cams @ M[:3, :3].T + M[:3, 3]  # where the cameras stood, as the object's belief moved
        keep_src = covisible(carried, cams_then, cams, facing_min_cos)
        keep_tgt = covisible(now, cams, cams_then, facing_min_cos)
        if keep_src.sum() >= MIN_COVISIBLE and keep_tgt.sum() >= MIN_COVISIBLE:
            src, tgt = carried[keep_src], now[keep_tgt]
    centre = src.mean(axis=0)
    radius = float(np.linalg.norm(src - centre, axis=1).max()) + 0.02
    chamfer_before = chamfer_distance(src, tgt, CHAMFER_CAP_M)
    res = register_local(src, tgt, centre, radius, dof="se3", grid_m=0.0)
    if res is None:
        return BeliefFit(np.eye(4), 0.0, 0.0, chamfer_before, chamfer_before, False, 0), carried
    T, _, n_pairs = res
    moved = carried @ T[:3, :3].T + T[:3, 3]
    shift = np.linalg.norm(moved - carried, axis=1)
    chamfer_after = chamfer_distance(src @ T[:3, :3].T + T[:3, 3], tgt, CHAMFER_CAP_M)
    believed_fit = chamfer_after <= (1.0 - MIN_GAIN) * chamfer_before
    fit = BeliefFit(
        T if believed_fit else np.eye(4),
        float(np.median(shift)),
        float(shift.max()),
        chamfer_before,
        chamfer_after,
        bool(believed_fit),
        int(n_pairs),
    )
    return fit, (moved if believed_fit else carried)
