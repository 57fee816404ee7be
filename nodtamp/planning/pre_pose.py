"""Pre-poses and straight TCP lines around a skill's adapted set-points (poses are (4, 4) world frame).

Every skill segment is entered from a pre-pose by a straight line and left by a lift (after a pick) or a
retreat (after a release); the motion planner only plans to the pre-pose. These functions choose those
poses; :mod:`nodtamp.planning.refine` tries them in order.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nodtamp.geometry import backed_off, interpolate_poses, lifted

__all__ = [
    "FAR_PRE_POSE_M",
    "after_skill",
    "approach_pose",
    "demo_direction",
    "line",
    "pre_poses",
    "retreat",
]

# Further pre-pose distances (m) for a held object, tried before ``approach_m``.
FAR_PRE_POSE_M = (0.12, 0.16)


# Lengths within this many steps of a whole number of steps count as that number (float round-off of a
# distance set to whole steps must not add a set-point).
LINE_ROUNDING = 1e-6


def line(T0: np.ndarray, T1: np.ndarray, step_m: float = 0.01) -> np.ndarray:
    """(n, 4, 4) TCP set-points from T0 (excluded) to T1, about ``step_m`` apart (at most that: a length of
    whole steps, as a pre-pose 5 cm back is, gives that many, whichever way its float rounds)."""
    n = max(2, int(math.ceil(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / step_m - LINE_ROUNDING)))
    return interpolate_poses(T0, T1, np.arange(1, n + 1) / n)


def approach_pose(
    poses: np.ndarray, distance: float, level: bool = False, direction: np.ndarray | None = None
) -> np.ndarray:
    """The first pose moved ``distance`` back along the trajectory's own direction (last -> first, or
    ``direction`` (3,) when given), or along the approach axis when the trajectory barely moves.
    ``level``: a mostly horizontal direction loses its vertical part (a sideways insertion that also
    settles a few mm would otherwise back off upwards, into the slab above the opening)."""
    d = poses[0][:3, 3] - poses[-1][:3, 3] if direction is None else np.asarray(direction, dtype=float)
    if np.linalg.norm(d) < 0.01:
        d = -poses[0][:3, 2]
    if level and abs(d[2]) < 0.5 * np.linalg.norm(d):
        d = np.array([d[0], d[1], 0.0])
    T = poses[0].copy()
    T[:3, 3] += distance * d / np.linalg.norm(d)
    return T


def demo_direction(adapted: Any) -> np.ndarray:
    """The skill's direction of motion (last -> first pose, (3,) world) as the demo moved, turned with the
    adapted key pose: a short insertion's adapted poses are each a few mm off, which tilts their own
    first-to-last direction by many degrees, and a pre-pose 8 cm back along it lands a centimetre or two
    beside the opening."""
    demo = np.asarray(adapted.skill.T_world_query, dtype=float)
    R = adapted.T_world_query[-1][:3, :3] @ demo[-1][:3, :3].T
    return R @ (demo[0][:3, 3] - demo[-1][:3, 3])


def pre_poses(
    poses: np.ndarray, approach_m: float, pick: bool, direction: np.ndarray | None = None
) -> list[np.ndarray]:
    """Pre-poses to try in order: ``approach_m`` back along the trajectory's own direction, then (a pick)
    along the TCP approach axis or (a held object) 2 cm higher -- one that grazes the table or a neighbour
    in the voxel-conservative planning scene may not leave room -- then the same at shorter distances; a
    held object tries the TCP axis only after every distance along the trajectory, and its direction is
    ``direction`` when given (:func:`demo_direction`).

    A held object (an object-object skill) first also backs off further (:data:`FAR_PRE_POSE_M`): a trimmed
    insertion starts with the object already in the opening, and ``approach_m`` back leaves part of it
    inside (measured: a mug 8 cm back from its cabinet insertion still reached 2 cm past the opening).
    """
    out = []
    distances = [x for x in (approach_m, 0.05, 0.03) if x <= approach_m] or [approach_m]
    if pick:
        for d in distances:
            out.extend((approach_pose(poses, d), backed_off(poses[0], d)))
        return out
    out.extend(approach_pose(poses, d, True, direction) for d in FAR_PRE_POSE_M if d > approach_m)
    for d in distances:
        T = approach_pose(poses, d, direction=direction)
        out.extend((T, lifted(T, 0.02)))
    # The TCP axis last: a held object's insertion direction is the trajectory's, and the hand may hold it
    # crosswise (a frame picked top-down and stood up in its stand has a horizontal TCP axis, and backing
    # off along it puts the peg beside the post, then drives it sideways into it).
    out.extend(backed_off(poses[0], d) for d in distances)
    return out


def after_skill(T_last: np.ndarray, pick: bool, lift_m: float, retreat_m: float) -> np.ndarray:
    """Where the TCP goes after a skill: ``lift_m`` straight up after a pick, ``retreat_m`` back after a
    release."""
    return lifted(T_last, lift_m) if pick else retreat(T_last, retreat_m)


def retreat(T_release: np.ndarray, distance: float) -> np.ndarray:
    """Back off along the approach axis; a top-down release (approach pointing down) also goes up."""
    T = backed_off(T_release, distance)
    if T_release[2, 2] < -0.7:
        T = lifted(T_release, distance)
    return T
