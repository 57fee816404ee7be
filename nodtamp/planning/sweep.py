"""Set-points tracked by IK as the controller will, and what the arm sweeps into on the way.

The motion planner checks only the way to a skill's pre-pose; the approach, the adapted set-points and the
retreat are tracked open loop. :func:`follow_ik` turns them into the joint path the controller's local IK
will follow, and :func:`sweep_collisions` checks that path in the planning scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nodtamp.geometry import rotation_angle
from nodtamp.planning.motion import SCENE_ATTACHMENT
from nodtamp.planning.pre_pose import line, retreat

__all__ = [
    "RETREAT_FRACTIONS",
    "SWEEP_MESSAGE",
    "arm_hits_table",
    "ends_in",
    "follow_ik",
    "ik_or_none",
    "retreat_clear_of_table",
    "same_set_points",
    "sweep_collisions",
    "sweep_message",
]

# A release's retreat that would end with the empty hand in the table is tried this much shorter, in order.
RETREAT_FRACTIONS = (1.0, 0.5, 0.25)

# Two adapted skills whose set-points all lie within these of each other are one skill to the arm.
SAME_SET_POINTS_M = 0.003
SAME_SET_POINTS_RAD = float(np.radians(3.0))

# The start of a motion failure's message when the set-points sweep the arm into another object.
SWEEP_MESSAGE = "the adapted set-points sweep the arm into "


def follow_ik(kin: Any, q: np.ndarray, poses: np.ndarray, path: list | None = None) -> np.ndarray | None:
    """Joints after tracking ``poses`` (K, 4, 4) from ``q`` (7,) the way the controller does (local IK,
    warm-started); each configuration on the way is appended to ``path`` when given. None where IK loses
    the poses."""
    for T in poses:
        res = kin.ik_local(T, q)
        if not res.success:
            res = kin.ik(T, q, n_random=8, max_joint_jump=0.6)
        if not res.success:
            return None
        q = res.q
        if path is not None:
            path.append(np.asarray(q, dtype=float))
    return q


def ik_or_none(kin: Any, T: np.ndarray, q: np.ndarray, seed: int) -> np.ndarray | None:
    """Joints (7,) reaching TCP pose ``T`` (4, 4), IK seeded at ``q`` with 20 random restarts; None if none."""
    res = kin.ik(T, q, n_random=20, rng=np.random.default_rng(seed))
    return res.q if res.success else None


def sweep_collisions(
    scene: Any, path: list, ignore: tuple[str, ...], empty_hand: bool = False
) -> tuple[Any, ...]:
    """Colliding pairs at the first configuration of ``path`` ((M, 7) joints tracked by IK) that collides
    in the planning scene with objects other than ``ignore``; () when the sweep is free. The held object
    is the scene's, or none with ``empty_hand``."""
    if len(path) < 1:
        return ()
    hit = scene.first_collision(
        np.asarray(path, dtype=float), ignore=ignore, attached=None if empty_hand else SCENE_ATTACHMENT
    )
    return () if hit is None else hit[1]


def arm_hits_table(scene: Any, path: list) -> bool:
    """Whether the empty arm hits the table (or itself) anywhere on ``path`` ((M, 7) joints tracked by IK)
    in the planning scene, every object left out (a look-ahead's objects are not where its belief puts
    them yet)."""
    return bool(sweep_collisions(scene, path, tuple(scene.object_names), empty_hand=True))


def ends_in(scene: Any, path: list, name: str) -> tuple[Any, ...]:
    """The colliding pairs of the empty hand at the last configuration of ``path`` ((M, 7) joints) with
    ``name`` alone in the planning scene (every other object ignored); () when it ends clear of it."""
    if len(path) < 1:
        return ()
    others = tuple(n for n in (*scene.object_names, "table") if n != name)
    hit = scene.first_collision(np.asarray(path[-1:], dtype=float), ignore=others, attached=None)
    return () if hit is None else hit[1]


def retreat_clear_of_table(
    kin: Any, scene: Any, q_release: np.ndarray, T_release: np.ndarray, back: list, retreat_m: float
) -> tuple[np.ndarray | None, list, np.ndarray | None, tuple[Any, ...]]:
    """A release's retreat that ends with the empty hand clear of the table: ``back`` (the joints tracked
    along the full retreat from ``q_release``) as it is when it does, else the retreat from ``T_release``
    (4, 4) shortened by :data:`RETREAT_FRACTIONS`. Returns the joints at its end (None where IK loses it),
    its path, where it ends (None: the full retreat) and the table pairs where even the shortest ends in
    the table (else ()).

    Backing off along an approach that points up drives the hand down; the next motion cannot start in
    the table, and the planning scene's sweep check leaves the table out (a held object's voxel model
    reaches below it)."""
    q_end, end = (back[-1] if back else q_release), None
    for f in RETREAT_FRACTIONS[1:]:
        hits = ends_in(scene, back, "table")
        if not hits:
            return q_end, back, end, ()
        end, back = retreat(T_release, f * retreat_m), []
        q_end = follow_ik(kin, q_release, line(T_release, end), back)
        if q_end is None:
            return None, back, end, ()
    return q_end, back, end, ends_in(scene, back, "table")


def sweep_message(hits: tuple[Any, ...]) -> str:
    """The failure message naming (up to three of) the colliding pairs ``hits``."""
    return SWEEP_MESSAGE + ", ".join(str(h) for h in hits[:3])


def same_set_points(T_a: np.ndarray, T_b: np.ndarray) -> bool:
    """Whether set-points (K, 4, 4) and (K', 4, 4) TCP poses are one skill to the arm: as many, each within
    ``SAME_SET_POINTS_M`` and ``SAME_SET_POINTS_RAD`` of its partner."""
    T_a, T_b = np.asarray(T_a), np.asarray(T_b)
    if T_a.shape != T_b.shape:
        return False
    dp = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)
    turn = rotation_angle(np.swapaxes(T_a[:, :3, :3], 1, 2) @ T_b[:, :3, :3])
    return bool(dp.max() <= SAME_SET_POINTS_M and turn.max() <= SAME_SET_POINTS_RAD)
