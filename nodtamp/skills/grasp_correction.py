"""The corrections of a pick outside the paper: rigid approach, contact shift, grasp check.

:func:`correct_grasp` applies them, as :class:`~nodtamp.skills.corrections.Corrections` switches them, to
the TCP poses Algorithm 1 gives for a hand-object skill; the pieces (:func:`grasp_mismatch`,
:func:`contact_shift`, :func:`grasp_registration`) judge and move a grasp by the observed points between
its finger pads. Points are world-frame ``(N, 3)`` arrays in metres; poses ``(4, 4)``, trajectories
``(K, 4, 4)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from nodtamp.digest import kept
from nodtamp.geometry import axis_angle_to_matrix, invert_pose
from nodtamp.skills.corrections import Correction, CorrectionLog, Corrections
from nodtamp.skills.local_registration import local_fits, near

__all__ = ["between_fingers", "contact_shift", "correct_grasp", "grasp_mismatch", "grasp_registration"]


def between_fingers(
    T_world_ee: np.ndarray, points: np.ndarray, *, corrections: Corrections | None = None
) -> np.ndarray:
    """Points (M, 3) in the TCP frame that lie between the finger pads of a gripper at ``T_world_ee``
    (the box ``Corrections.finger_box_m``)."""
    c = corrections or Corrections()
    local = (np.asarray(points, dtype=float) - T_world_ee[:3, 3]) @ T_world_ee[:3, :3]
    return local[np.all(np.abs(local) <= np.asarray(c.finger_box_m), axis=1)]


class _DemoContact:
    """The demo object's points between the pads at ``T_demo_ee`` (TCP frame) and their KD-tree, made once
    where many candidate grasps are judged against the same demo grasp (:func:`grasp_registration`)."""

    def __init__(self, T_demo_ee: np.ndarray, demo_points: np.ndarray, c: Corrections):
        self.points = between_fingers(np.asarray(T_demo_ee, dtype=float), demo_points, corrections=c)
        self._tree: cKDTree | None = None

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree


def grasp_mismatch(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, T_world_ee: np.ndarray, points: np.ndarray,
    tau_m: float | None = None, *, corrections: Corrections | None = None, _demo: _DemoContact | None = None,
) -> float:
    """How unlike the demo's a grasp is (metres, 0 .. 2 ``tau_m``): the two-way Chamfer distance, truncated
    at ``tau_m`` (default ``Corrections.grasp_mismatch_tau_m``), between the demo object's points between
    the finger pads at ``T_demo_ee`` and the observed ``points`` (M, 3) between the pads at ``T_world_ee``,
    both in their TCP frames. A wall held across its thickness, as demonstrated, scores 2-3 mm on another
    mug; the same wall slid along, or air (fewer than ``contact_min_points`` points), scores ``2 tau_m``."""
    c = corrections or Corrections()
    tau_m = c.grasp_mismatch_tau_m if tau_m is None else tau_m
    demo = _demo or _DemoContact(T_demo_ee, demo_points, c)
    here = between_fingers(np.asarray(T_world_ee, dtype=float), points, corrections=c)
    if len(here) < c.contact_min_points or len(demo.points) < c.contact_min_points:
        return 2 * tau_m
    d1, _ = cKDTree(here).query(demo.points, distance_upper_bound=tau_m)
    d2, _ = demo.tree.query(here, distance_upper_bound=tau_m)
    return float(np.minimum(d1, tau_m).mean() + np.minimum(d2, tau_m).mean())


def contact_shift(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, T_world_ee: np.ndarray, points: np.ndarray,
    iters: int = 4, min_points: int | None = None, *, corrections: Corrections | None = None,
    _demo: _DemoContact | None = None,
) -> np.ndarray | None:
    """World translation (3,) that puts the observed points between the fingers where the demo had them.

    A local grasp refinement on the perceived cloud after ndf-optimize: in the demo, the points the pads
    closed on had a centroid c_demo in the TCP frame (across the closing axis y and along the approach z);
    the adapted grasp is moved along its own y and z until the observed points between its fingers have
    the same centroid (a few fixed-point steps). The blurry NDF places grasps a centimetre or two off
    the wall they should straddle; the points themselves are sharp. None when either grasp has fewer
    than ``min_points`` (default ``Corrections.contact_min_points``) points between the fingers (nothing
    to align).
    """
    c = corrections or Corrections()
    min_points = c.contact_min_points if min_points is None else min_points
    demo = (_demo or _DemoContact(T_demo_ee, demo_points, c)).points
    if len(demo) < min_points:
        return None
    c_demo = demo.mean(0)
    T = np.array(T_world_ee, dtype=float)
    total = np.zeros(3)
    for _ in range(iters):
        here = between_fingers(T, points, corrections=c)
        if len(here) < min_points:
            break
        d = here.mean(0) - c_demo
        d[0] = 0.0  # along the pad width the grasp may slide (a rim or a handle bar is uniform there)
        step = T[:3, :3] @ d
        T[:3, 3] += step
        total += step
        if np.linalg.norm(step) < 5e-4:
            break
    return total if np.any(total) else None


@kept(64)
def grasp_registration(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, points: np.ndarray, *, corrections: Corrections | None = None
) -> np.ndarray | None:
    """The demo grasp ``T_demo_ee`` (4, 4) placed on the observed object ``points`` (M, 3) where its pads
    hold what the demo's held in ``demo_points`` (N, 3): every heading and shift of the coarse search
    (``Corrections.grasp_search_*``) carries the demo grasp, contact-shifted (:func:`contact_shift`), and is
    scored by :func:`grasp_mismatch`; the best one's demo region around the grasp is then registered onto
    the observed points (``xyz_yaw``, the gates of :func:`~nodtamp.skills.local_registration.local_correction`).
    Returns the TCP pose (4, 4), or None when no heading holds anything between the pads.

    The second candidate of the grasp check: it matches the part that is grasped, where the registration
    of a whole mug's body leaves the handle's heading free. It does not depend on where the field put the
    grasp, so a pick adapted again from another minimum of its key pose gets the same answer: kept
    (:func:`nodtamp.digest.kept`)."""
    c = corrections or Corrections()
    T_demo_ee = np.asarray(T_demo_ee, dtype=float)
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    mu_d, mu_p = demo_points.mean(0), points.mean(0)
    demo = _DemoContact(T_demo_ee, demo_points, c)  # the same for every candidate below

    def scored(turn_deg: float, shift: tuple[float, float, float]) -> tuple[float, float, np.ndarray]:
        M = np.eye(4)
        M[:3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(turn_deg)]))
        M[:3, 3] = mu_p + shift - M[:3, :3] @ mu_d
        T = M @ T_demo_ee
        moved = contact_shift(T_demo_ee, demo_points, T, points, corrections=c, _demo=demo)
        if moved is not None:
            T[:3, 3] += moved
        return grasp_mismatch(T_demo_ee, demo_points, T, points, corrections=c, _demo=demo), turn_deg, T

    # Headings x heights first, then the horizontal shifts about the best three headings only (a tenth of
    # the evaluations of the full grid; on the 9 held-out mugs the same answers).
    first = sorted((scored(t, (0.0, 0.0, dz)) for t in c.grasp_search_turns_deg for dz in c.grasp_search_dz_m),
                   key=lambda s: s[0])
    turns = list(dict.fromkeys(s[1] for s in first))[:3]
    second = [scored(t, (dx, dy, dz)) for t in turns for dx in c.grasp_search_dxy_m for dy in c.grasp_search_dxy_m
              for dz in c.grasp_search_dz_m if dx or dy]
    # A rim is the same all round: its headings score within a few per cent of each other, and the lowest
    # is any rim point -- measured on TableClear, one 85 deg round from the demo's, whose place had no IK.
    # Ties go to the demo's own heading (the turn nearest 0), as in target_heading.
    lowest = min(s[0] for s in first + second)
    ties = [s for s in first + second if s[0] <= lowest * (1.0 + c.grasp_tie_ratio)]
    mis, _, T_best = min(ties, key=lambda s: (abs((s[1] + 180.0) % 360.0 - 180.0), s[0]))
    if mis >= 2 * c.grasp_mismatch_tau_m:  # nothing between the pads at any heading
        return None
    region = near(demo_points, T_demo_ee[:3, 3][None], c.grasp_region_m)
    # No translation grid after the ICP: the contact shift that follows centres the pads.
    fits = local_fits(demo_points, region, T_demo_ee, T_best, points, "xyz_yaw", (0.0,), grid_m=0.0, corrections=c)
    return fits[0][2] @ T_best if fits else T_best


def _contact_shifted(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, poses: np.ndarray, points: np.ndarray, meta: dict,
    c: Corrections,
) -> np.ndarray:
    """``poses`` (K, 4, 4) moved by :func:`contact_shift` of their last pose (recorded in ``meta``)."""
    poses = np.array(poses, dtype=float)
    shift = contact_shift(T_demo_ee, demo_points, poses[-1], points, corrections=c)
    if shift is not None:
        poses[:, :3, 3] += shift
        meta["contact_shift_m"] = shift
    return poses


def correct_grasp(
    demo_traj: np.ndarray,
    demo_points: np.ndarray,
    poses: np.ndarray,
    points: np.ndarray,
    corrections: Corrections,
    log: CorrectionLog,
    others_refined: bool = True,
    before_tight: bool = False,
) -> tuple[np.ndarray, dict]:
    """A pick's TCP poses (K, 4, 4), as Algorithm 1 gave them on the observed object ``points`` (M, 3), with
    the enabled grasp corrections applied: rigid approach, contact shift, grasp check (see
    :class:`~nodtamp.skills.corrections.Corrections`). ``demo_traj`` (K, 4, 4): the demo's TCP poses;
    ``demo_points`` (N, 3): its object's cloud. Returns the poses and ``meta`` (``contact_shift_m`` (3,),
    ``grasp_mismatch_m`` {field, registration}, ``grasp_registration`` (4, 4) where taken); ``log`` records
    what fired. ``others_refined``: whether the poses before the key pose were refined by the field (False:
    they already follow the key pose rigidly, and the rigid approach's move is not measured).
    ``before_tight``: the plan next sets the object down in a tight placement (a peg in its hole): the
    registration's grasp is taken at any lead, not only by more than ``grasp_take_margin_m``."""
    c = corrections
    T_demo_ee = demo_traj[-1]
    if c.rigid_approach:
        # Each pose refined on its own drifts in heading where the hand is far above the object (the field
        # says little there): measured 26-54 deg between the first and the last pose on 4 of 16 picks, an
        # open hand sweeping through the object on its way down (on ToolHang the tool pushed 65 mm). The
        # demo's approach moved rigidly onto the key pose keeps the line.
        rigid = poses[-1] @ invert_pose(T_demo_ee) @ demo_traj
        if others_refined:
            log.taken(Correction.RIGID_APPROACH,
                      max_move_m=float(np.linalg.norm(rigid[:, :3, 3] - poses[:, :3, 3], axis=1).max()))
        else:
            log.taken(Correction.RIGID_APPROACH)
        poses = rigid
    meta: dict = {}

    def shifted(poses: np.ndarray, meta: dict) -> np.ndarray:
        return _contact_shifted(T_demo_ee, demo_points, poses, points, meta, c) if c.contact_shift else poses

    poses = shifted(poses, meta)
    if c.grasp_check:
        # The field's grasp is checked against a second candidate, the demo grasp on the registered object
        # cloud, and the one whose pads hold the observed points as the demo's held its object's wins
        # (grasp_mismatch). The field puts a grasp beside the object, or on a mug's rim a quarter turn round
        # from where its heading fits the wall (closing axis 50-85 deg off the wall's normal on 7 of 20
        # TableClear picks: the fingers slide along the wall).
        mis = grasp_mismatch(T_demo_ee, demo_points, poses[-1], points, corrections=c)
        T_reg = None
        if mis > c.grasp_mismatch_ok_m:
            log.fired(Correction.GRASP_CHECK, field_mismatch_m=mis)
            T_reg = grasp_registration(T_demo_ee, demo_points, points, corrections=c)
        if T_reg is not None:
            reg_meta: dict = {}
            reg = shifted(T_reg @ invert_pose(T_demo_ee) @ demo_traj, reg_meta)
            mis_reg = grasp_mismatch(T_demo_ee, demo_points, reg[-1], points, corrections=c)
            meta["grasp_mismatch_m"] = {"field": mis, "registration": mis_reg}
            # Either grasp of a near-tie holds the part as the demo did, and a loose placement (a mug into a
            # bin or a cabinet) tolerates the difference: the field's stands. Before a tight one the
            # registration's sub-millimetre lead counted (development seeds: a margin there lost 4 of 13
            # ToolHang hangs).
            margin = 0.0 if before_tight else c.grasp_take_margin_m
            log.fired(Correction.GRASP_CHECK, registration_mismatch_m=mis_reg, take_margin_m=margin)
            if mis_reg < mis - margin:
                poses, meta = reg, {**reg_meta, "grasp_registration": T_reg,
                                    "grasp_mismatch_m": meta["grasp_mismatch_m"]}
                log.taken(Correction.GRASP_CHECK)
    if c.contact_shift:
        log.fired(Correction.CONTACT_SHIFT)
        if "contact_shift_m" in meta:  # the shift of the grasp kept
            log.taken(Correction.CONTACT_SHIFT, shift_m=float(np.linalg.norm(meta["contact_shift_m"])))
    return poses, meta
