"""The two grasp variants of a pick -- as adapted, and turned half a turn about the approach axis -- and
which of them to try first: the one whose next skill the arm can carry out with the object in the hand.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from nodtamp.planning.sweep import follow_ik, ik_or_none
from nodtamp.skills import GRIPPER, HAND_OBJECT, AdaptationError, grasp_relation

__all__ = ["HALF_TURN_Z", "first_carried_out", "order_by_next_reach", "tracks"]

HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # a TCP frame turned by pi about its approach (z) axis

R = TypeVar("R")


def first_carried_out(
    n: int, reach: Callable[[int], R], carried_out: Callable[[R], bool], order: Callable[[], list[int]] | None,
) -> tuple[int, R]:
    """The first of ``n`` variants that the arm can carry out, in the order ``order()`` gives (None: 0, 1, ...):
    its index and ``reach(index)``; where none can, the last one tried and its reach. ``reach`` is called at
    most once per variant. Which one comes first matters only where both can be carried out, so ``order``
    (a look-ahead, an adaptation of the next skill) is asked only once variant 0 can be: a pick the arm
    cannot carry out either way costs no look-ahead, and the answer is that of ordering first."""
    reaches: dict[int, R] = {}

    def reach_of(k: int) -> R:
        if k not in reaches:
            reaches[k] = reach(k)
        return reaches[k]

    ks = list(range(n))
    if order is not None and n > 1 and carried_out(reach_of(0)):
        ks = order()
    for k in ks:
        if carried_out(reach_of(k)):
            return k, reaches[k]
    return ks[-1], reaches[ks[-1]]


def tracks(kin: Any, poses: np.ndarray, q: np.ndarray, seed: int) -> bool:
    """Whether the arm can carry out set-points ``poses`` (K, 4, 4): the key (last) pose in reach, and the
    set-points followed from the first one's IK (a key pose in reach may still leave the way in beyond
    the joint limits: a frame carried into its stand). ``q`` (7,) seeds the IK."""
    if ik_or_none(kin, poses[-1], q, seed) is None:
        return False
    q_first = ik_or_none(kin, poses[0], q, seed)
    return q_first is not None and follow_ik(kin, q_first, poses) is not None


def order_by_next_reach(
    variants: list[np.ndarray], next_cand: Any, target: str, clouds: Mapping[str, Any], state: Mapping,
    adapt: Any, kin: Any, q: np.ndarray, seed: int,
) -> tuple[list[np.ndarray], Any]:
    """The grasp variants of a pick (as is, turned half a turn) with those first whose next skill -- an
    object-object skill on the picked object -- the arm can track: its key pose in reach, and its
    set-points followed from the first one's IK.

    A bar or a rim grasped from above closes on the same contacts either way round, but the next skill
    carries the object in the hand: with the grasp turned, its TCP poses turn by the same half turn about
    their approach axis (``T_obj_ee`` is post-multiplied by it), which may leave the wrist's range (a
    tool hung on a hook from the far side). Looked ahead by adapting the next skill once (its object
    poses do not depend on the grasp); the order is kept when every variant or none reaches. Returns the
    ordered variants and that adaptation (None when there was none): with ``state`` holding the first
    variant's grasp it is the next step's own, which then need not adapt again."""
    skill = next_cand.skill
    if skill.mode == HAND_OBJECT or next_cand.bindings.get(skill.params[0], skill.params[0]) != target:
        return variants, None
    look = dict(state)
    look[(target, GRIPPER)] = grasp_relation(variants[0][-1], np.asarray(clouds[target].points))
    try:
        a = adapt(skill, clouds, next_cand.bindings, look)
    except AdaptationError:
        return variants, None

    reach = [tracks(kin, a.T_world_ee @ (HALF_TURN_Z if k else np.eye(4)), q, seed) for k in range(2)]
    if reach[0] or not reach[1]:
        return variants, a
    return [variants[1], variants[0]], a
