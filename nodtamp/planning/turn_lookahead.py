"""A placement turned about a vertical axis it is symmetric about -- a peg in a round hole -- so that it
and a later skill on the placed object are in reach (the ``turn_lookahead`` correction).

A frame whose peg stands in a round hole can stand at any heading; the field and the target registration
give it one (the demo's, relative to the stand), and the tool hung on it later must be reached at that
heading. Where the later skill, or the placement itself from its own direction, cannot be carried out as
planned, the placement is turned about the inserted part's vertical axis by a turn that brings both into
reach -- when the target's cloud around that axis looks the same after the turn (a round hole turned is
the same hole; a square one is not).

Looked ahead by adapting the later skills once on the belief after the placement (the placed object's
cloud moved as the plan moves it): the pick of the object the later skill carries, then the later skill.
Turning the placement turns the placed object, and the later skill with it. That turned later skill is
the one the plan then uses (:class:`Foreseen`): adapting it again on the turned belief cost one more
adaptation and gave another answer than the one whose reach the look-ahead had checked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from nodtamp.geometry import invert_pose, make_pose, rot_z
from nodtamp.perception import PointCloud
from nodtamp.planning.grasp_variants import HALF_TURN_Z
from nodtamp.planning.pre_pose import after_skill, demo_direction, line, pre_poses
from nodtamp.planning.sweep import follow_ik, ik_or_none
from nodtamp.skills import HAND_OBJECT, AdaptationError, Correction, CorrectionUse

__all__ = [
    "Foreseen", "Trackable", "Turn", "choose_turn", "circle_centre", "insertion_axis", "later_skill_on", "rim_symmetry",
    "symmetric_under_turn", "tracked_from_pre_pose", "turn_for_later", "turned", "widest_run_middle",
]

# Turns tried: every TURN_STEP_DEG around the circle.
TURN_STEP_DEG = 15.0
# The inserted part: the placed object's points this far below the target's top, within this distance
# (horizontally) of the target's points.
INSERT_DEPTH_M = 0.005
FOOTPRINT_M = 0.01
# The target's points around the axis that must map onto themselves under a turn: those within this band
# beyond the target's nearest points to the axis (a hole's rim) and within SYMMETRY_TOP_M of the highest of
# them (the rim's top, which every camera above sees; the hole's inside wall is seen through the opening
# from one side only), at least SYMMETRY_MIN_POINTS of them, all but SYMMETRY_MISS_FRACTION of the turned
# points within SYMMETRY_TOL_M of one (or of twice the points' own spacing, where wider: a sparse sample
# of a rim leaves a few turned points between samples).
SYMMETRY_BAND_M = 0.005
SYMMETRY_TOP_M = 0.003
SYMMETRY_MIN_POINTS = 8
SYMMETRY_TOL_M = 0.002
SYMMETRY_MISS_FRACTION = 0.1
# Pre-poses the look-ahead tries (each costs an IK with restarts): the far ones and the configured distance.
LOOKAHEAD_PRE_POSES = 3


@dataclass(frozen=True, eq=False)
class Turn:
    """A placement turned by ``theta_rad`` about the vertical through ``axis_xy`` (2,) metres (world):
    its TCP set-points ``T_world_ee`` (K, 4, 4); ``fired``: the later skill was out of reach as planned.
    ``later``: the later skill as the look-ahead adapted it, turned with the placement, and ``later_state``
    the accumulated constraints it was adapted in (the look-ahead's pick of the object it carries)."""

    theta_rad: float
    axis_xy: np.ndarray
    T_world_ee: np.ndarray
    fired: bool = True
    later: Any = None
    later_state: Mapping | None = None


def turned(T: np.ndarray, axis_xy: np.ndarray, theta: float) -> np.ndarray:
    """Poses ``T`` (..., 4, 4) turned by ``theta`` (rad) about the vertical line through ``axis_xy`` (2,)."""
    c = np.array([axis_xy[0], axis_xy[1], 0.0])
    R = rot_z(theta)
    return make_pose(R, c - R @ c) @ T


def circle_centre(xy: np.ndarray) -> np.ndarray:
    """Centre (2,) of the least-squares circle through points ``xy`` (N, 2) (Kasa's algebraic fit): a
    camera sees half of a lying peg, whose points' mean is off its axis by two thirds of its radius."""
    A = np.column_stack([xy, np.ones(len(xy))])
    b = -(xy**2).sum(1)
    D, E, _ = np.linalg.lstsq(A, b, rcond=None)[0]
    return np.array([-D / 2.0, -E / 2.0])


def insertion_axis(P_held: np.ndarray, P_target: np.ndarray) -> np.ndarray | None:
    """The (x, y) (2,) of the vertical axis of the part of ``P_held`` (N, 3) inside ``P_target`` (M, 3)
    (both world metres, the held object where the placement leaves it), or None where no part of the
    held object is lower than the target's top within the target's footprint."""
    flat = cKDTree(P_target[:, :2])
    d, idx = flat.query(P_held[:, :2])
    over = d < FOOTPRINT_M
    if not over.any():
        return None
    z_top = float(np.max(P_target[idx[over], 2]))
    inside = P_held[over & (P_held[:, 2] < z_top - INSERT_DEPTH_M)]
    if len(inside) < SYMMETRY_MIN_POINTS:
        return None
    centre = circle_centre(inside[:, :2])
    spread = float(np.max(np.linalg.norm(inside[:, :2] - inside[:, :2].mean(0), axis=1)))
    # A part that is no arc (a flat blade) fits a circle far off or not at all: its mean, then.
    if not np.all(np.isfinite(centre)) or np.linalg.norm(centre - inside[:, :2].mean(0)) > spread:
        return inside[:, :2].mean(0)
    return centre


def _rim(P_target: np.ndarray, centre_xy: np.ndarray) -> np.ndarray:
    """The target's points (M, 3) of the band nearest the vertical through ``centre_xy`` (2,) (beyond the
    nearest of them by ``SYMMETRY_BAND_M``), and of those the top (``SYMMETRY_TOP_M``)."""
    r = np.linalg.norm(P_target[:, :2] - centre_xy, axis=1)
    near = P_target[r < np.percentile(r, 1) + SYMMETRY_BAND_M]
    return near[near[:, 2] >= near[:, 2].max() - SYMMETRY_TOP_M] if len(near) else near


def _hole_centre(rim: np.ndarray, axis_xy: np.ndarray, sectors: int = 24) -> np.ndarray:
    """Centre (2,) of the hole a rim's points (M, 3) surround: the circle through the innermost point of
    each angular sector about ``axis_xy`` (2,) (the hole's edge), twice, the second time about the first
    answer."""
    centre = np.asarray(axis_xy, dtype=float)
    for _ in range(2):
        d = rim[:, :2] - centre
        k = ((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors
        r = np.linalg.norm(d, axis=1)
        edge = [rim[k == s][np.argmin(r[k == s]), :2] for s in range(sectors) if np.any(k == s)]
        if len(edge) < SYMMETRY_MIN_POINTS:
            return np.asarray(axis_xy, dtype=float)
        centre = circle_centre(np.asarray(edge))
    return centre


def rim_symmetry(P_target: np.ndarray, axis_xy: np.ndarray) -> Callable[[float], bool]:
    """Whether the target's points (M, 3) nearest the vertical axis through ``axis_xy`` (2,) -- the top of
    the band beyond the nearest of them, the rim of a hole -- map onto themselves turned by a given angle
    (rad) about the rim's centre, all but a few (``SYMMETRY_MISS_FRACTION``) within a tolerance of one: the
    rim, its centre and its tree found once, for every turn asked about."""
    axis_xy = np.asarray(axis_xy, dtype=float)
    near = _rim(P_target, axis_xy)
    if len(near) < SYMMETRY_MIN_POINTS:
        return lambda theta: False
    # About the rim's own centre: the axis comes from the inserted part, which may stand a millimetre or
    # two off the hole's centre, and both the band cut about it and a turn about it would be lopsided.
    centre = _hole_centre(near, axis_xy)
    if np.linalg.norm(centre - axis_xy) <= SYMMETRY_BAND_M:
        near = _rim(P_target, centre)
        if len(near) < SYMMETRY_MIN_POINTS:
            return lambda theta: False
    else:
        centre = axis_xy
    tree = cKDTree(near)
    tol = max(SYMMETRY_TOL_M, 2.0 * float(np.median(tree.query(near, k=2)[0][:, 1])))

    def symmetric(theta: float) -> bool:
        M = turned(np.eye(4), centre, theta)
        d, _ = tree.query(near @ M[:3, :3].T + M[:3, 3])
        return bool(np.mean(d > tol) <= SYMMETRY_MISS_FRACTION)

    return symmetric


def symmetric_under_turn(P_target: np.ndarray, axis_xy: np.ndarray, theta: float) -> bool:
    """:func:`rim_symmetry` of ``P_target`` (M, 3) about ``axis_xy`` (2,) for the one turn ``theta`` (rad)."""
    return rim_symmetry(P_target, axis_xy)(theta)


def later_skill_on(candidates: Sequence[Any], i_step: int, placed: str) -> tuple[Any, Any] | None:
    """(the pick, the object-object skill) of the two steps after ``i_step`` when the second puts the
    object the first picks onto ``placed`` (hang a tool on the frame just put into its stand); else None."""
    if i_step + 2 >= len(candidates):
        return None
    pick, later = candidates[i_step + 1], candidates[i_step + 2]
    if pick.skill.mode != HAND_OBJECT or later.skill.mode == HAND_OBJECT:
        return None
    picked = pick.bindings.get(pick.skill.target, pick.skill.target)
    carried = later.bindings.get(later.skill.params[0], later.skill.params[0])
    onto = later.bindings.get(later.skill.target, later.skill.target)
    return (pick, later) if carried == picked and onto == placed and picked != placed else None


Trackable = Callable[[np.ndarray, "np.ndarray | None", bool], bool]
"""(TCP set-points (K, 4, 4), direction of motion (3,) or None, pick?) -> whether the arm can carry them out."""


def tracked_from_pre_pose(
    kin: Any, q: np.ndarray, seed: int, approach_m: float, lift_m: float, retreat_m: float, poses: np.ndarray,
    direction: np.ndarray | None, pick: bool, *, arm_hits: Callable[[list], bool] | None = None,
) -> bool:
    """Whether one of the first pre-poses (:func:`pre_poses`) of set-points ``poses`` (K, 4, 4) has IK
    (seeded at ``q`` (7,)) from which the approach, the set-points and the lift or retreat are tracked as
    refinement tracks them: a look-ahead's check, without the motion to the pre-pose. ``arm_hits``: given
    the tracked joints ((7,) each, in order), whether the arm collides on the way (a turned hang can swing
    the elbow into the table); None checks no collisions."""
    after = after_skill(poses[-1], pick, lift_m, retreat_m)
    for pre in pre_poses(poses, approach_m, pick, direction)[:LOOKAHEAD_PRE_POSES]:
        way = np.concatenate([line(pre, poses[0]), poses, line(poses[-1], after)])
        # Two IK branches for the pre-pose: the motion planner's may be another than the first found.
        for s in (seed, seed + 1):
            q_pre = ik_or_none(kin, pre, q, s)
            path: list = []
            if q_pre is not None and follow_ik(kin, q_pre, way, path) is not None:
                if arm_hits is None or not arm_hits(path):
                    return True
    return False


def choose_turn(
    a: Any, held: str, target: str, clouds: Mapping[str, Any], T_world_ee_grasp: np.ndarray, later: tuple[Any, Any],
    adapt: Any, trackable: Trackable,
) -> Turn | None:
    """The turn of the adapted placement ``a`` (of ``held`` on ``target``) in the middle of the widest run of
    turns that keep it on the target's symmetry and bring it (from its own direction) and the ``later``
    skills (:func:`later_skill_on`) into reach, as ``trackable`` judges set-points
    (:func:`widest_run_middle`); a Turn of 0 with ``fired=False`` when all are in reach as planned, and
    with ``fired=True`` when no turn helps; None when the look-ahead cannot tell (no inserted part, the
    later skills not adapted). ``clouds``: the belief before the placement; ``T_world_ee_grasp``: the held
    object's grasp."""
    poses = a.T_world_ee
    P_held = np.asarray(clouds[held].points, dtype=float)
    T_move = poses[-1] @ invert_pose(T_world_ee_grasp)
    P_placed = P_held @ T_move[:3, :3].T + T_move[:3, 3]
    P_target = np.asarray(clouds[target].points, dtype=float)
    axis = insertion_axis(P_placed, P_target)
    if axis is None:
        return None
    belief = dict(clouds)
    belief[held] = PointCloud(clouds[held].name, clouds[held].category, P_placed.astype(np.float32))
    pick, skill = later
    try:
        a_pick = adapt(pick.skill, belief, pick.bindings, a.constraints, next_skill=skill.skill)
        a_later = adapt(skill.skill, belief, skill.bindings, a_pick.constraints)
    except AdaptationError:
        return None
    H, H_dir, place_dir = a_later.T_world_ee, demo_direction(a_later), demo_direction(a)

    def later_reaches(theta: float) -> bool:
        H_theta, d = turned(H, axis, theta), rot_z(theta) @ H_dir
        return trackable(H_theta, d, False) or trackable(H_theta @ HALF_TURN_Z, d, False)

    # The placement itself must be reachable too, from its own direction: where the arm can only reach the
    # insertion's line at a heading that puts the hand crosswise, the only pre-poses left back off along
    # the TCP axis, beside the hole, and the motion drives the peg sideways into the post (measured on
    # ToolHang: no IK for any pre-pose 3-16 cm above the hole at the planned heading, all of them at
    # 30 deg or more either way).
    if later_reaches(0.0) and trackable(poses, place_dir, False):
        return Turn(0.0, axis, poses, fired=False, later=a_later, later_state=a_pick.constraints)
    # Every turn either way, steps of TURN_STEP_DEG around the circle; the look-ahead's later skill is
    # adapted once, and the real one will be adapted again on the turned frame, so the turn taken is the
    # middle of the widest run of turns that pass, not the edge of one.
    symmetric = rim_symmetry(P_target, axis)
    n = int(round(360.0 / TURN_STEP_DEG))
    thetas = np.radians(TURN_STEP_DEG) * np.array([k if k <= n // 2 else k - n for k in range(n)])

    def passes(theta: float) -> bool:
        return (theta != 0.0 and symmetric(theta) and later_reaches(theta)
                and trackable(turned(poses, axis, theta), rot_z(theta) @ place_dir, False))

    k = widest_run_middle([passes(float(t)) for t in thetas])
    if k is None:
        return Turn(0.0, axis, poses, later=a_later, later_state=a_pick.constraints)
    theta = float(thetas[k])
    return Turn(theta, axis, turned(poses, axis, theta), later=turned_skill(a_later, axis, theta),
                later_state=a_pick.constraints)


def turned_skill(a: Any, axis_xy: np.ndarray, theta: float) -> Any:
    """The adapted skill ``a`` with its TCP and query-frame trajectories turned by ``theta`` (rad) about the
    vertical through ``axis_xy`` (2,): the same skill on its target turned so (the held object's query frame
    ``T_world_query0`` is not on the target and stays)."""
    T_world_query = None if a.T_world_query is None else turned(a.T_world_query, axis_xy, theta)
    return dataclasses.replace(a, T_world_ee=turned(a.T_world_ee, axis_xy, theta), T_world_query=T_world_query)


class Foreseen:
    """``adapt`` (the planner's skill adaptation, see ``nodtamp.planning.refine.Adapt``), except for the one
    later skill a turn look-ahead adapted (:meth:`keep`): asked for that skill, with the same bindings, in
    the accumulated constraints it was adapted in (the same grasp of the object it carries, or that grasp
    turned half a turn about its approach axis, whose TCP poses turn the same way), the turned look-ahead's
    answer is given, marked ``meta["foreseen"]``. The belief it was adapted on is the one the
    plan reaches by then: the placed object's cloud moved by the turned placement, nothing else moved."""

    def __init__(self, adapt: Callable[..., Any]):
        self._adapt = adapt
        self._kept: Turn | None = None

    def __call__(self, skill: Any, clouds: Mapping[str, Any], bindings: Mapping[str, str], state: Mapping,
                 rank: int = 0, **kwargs: Any) -> Any:
        t = self._kept
        if rank == 0 and t is not None and skill is t.later.skill and dict(bindings) == dict(t.later.bindings):
            flipped = _grasps_flipped(state, t.later_state)
            if flipped is not None:
                a = t.later
                if flipped:  # the carried object held by the other grasp variant: its TCP turned with it
                    T_ee_query = None if a.T_ee_query is None else HALF_TURN_Z @ a.T_ee_query
                    a = dataclasses.replace(a, T_world_ee=a.T_world_ee @ HALF_TURN_Z, T_ee_query=T_ee_query)
                return dataclasses.replace(a, meta={**a.meta, "foreseen": 1.0})
        if rank:
            return self._adapt(skill, clouds, bindings, state, rank=rank, **kwargs)
        return self._adapt(skill, clouds, bindings, state, **kwargs)

    def keep(self, turn: Turn | None) -> None:
        """Give ``turn.later`` from now on (None: forget the one kept)."""
        self._kept = turn if turn is not None and turn.later is not None else None


def _grasps_flipped(a: Mapping, b: Mapping | None) -> bool | None:
    """Whether the accumulated-constraint maps ``a`` and ``b`` hold the same relations (4x4 poses within 1e-9):
    False where they do, True where they do but for one grasp turned half a turn about its approach axis
    (``a[k] = b[k] @ HALF_TURN_Z``, the other grasp variant of a pick), None otherwise."""
    if b is None or set(a) != set(b):
        return None
    n_turned = 0
    for k in a:
        if np.allclose(a[k], b[k], rtol=0.0, atol=1e-9):
            continue
        if not np.allclose(a[k], np.asarray(b[k]) @ HALF_TURN_Z, rtol=0.0, atol=1e-9):
            return None
        n_turned += 1
    return None if n_turned > 1 else n_turned == 1


def widest_run_middle(ok: Sequence[bool]) -> int | None:
    """The index of the middle of the longest run of True in ``ok``, read as a circle (index 0 follows the
    last); of two middles, or two runs as long, the one nearer index 0 around the circle. None if none."""
    n = len(ok)
    if not any(ok):
        return None
    if all(ok):
        return 0
    start = next(i for i in range(n) if not ok[i])  # a run never wraps past a False
    runs, i = [], start
    for step in range(1, n + 1):
        j = (start + step) % n
        if ok[j] and not ok[(j - 1) % n]:
            i = j
        if ok[j] and not ok[(j + 1) % n]:
            runs.append((i, (j - i) % n + 1))
    def around(k: int) -> int:
        return min(k % n, (-k) % n)

    best = max(runs, key=lambda r: (r[1], -min(around(r[0] + (r[1] - 1) // 2), around(r[0] + r[1] // 2))))
    mids = {(best[0] + (best[1] - 1) // 2) % n, (best[0] + best[1] // 2) % n}
    return min(mids, key=around)


def turn_for_later(
    a: Any, i_step: int, candidates: Sequence[Any], clouds: Mapping[str, Any], T_world_ee_grasp: np.ndarray,
    adapt: Any, trackable: Trackable,
) -> tuple[Any, str | None, Turn | None]:
    """The adapted placement ``a`` of step ``i_step`` of a plan's ``candidates``, turned by
    :func:`choose_turn` where a later skill on the placed object needs it, with the ``turn_lookahead``
    correction recorded on it where the look-ahead ran; a message saying so where it was turned; and the
    Turn (None where the look-ahead could not tell), whose ``later`` skill the plan is to use."""
    later = later_skill_on(candidates, i_step, a.bindings[a.skill.params[0]])
    if later is None:
        return a, None, None
    turn = choose_turn(a, a.bindings[a.skill.params[0]], a.bindings[a.skill.target], clouds, T_world_ee_grasp, later,
                       adapt, trackable)
    if turn is None:
        return a, None, None
    taken = turn.theta_rad != 0.0
    detail = {"turn_deg": float(np.degrees(turn.theta_rad))} if taken else {}
    used = (*a.corrections_used, CorrectionUse(Correction.TURN_LOOKAHEAD, turn.fired, taken, detail))
    if not taken:
        return dataclasses.replace(a, corrections_used=used), None, turn
    message = (f"turned {detail['turn_deg']:+.0f} deg about the inserted part's axis, so that it and "
               f"{later[1].label} are in reach")
    a = dataclasses.replace(turned_skill(a, turn.axis_xy, turn.theta_rad), corrections_used=used)
    return a, message, turn
