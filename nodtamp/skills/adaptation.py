"""Skill adaptation (paper Sec. 4.1 and appendix Algorithm 1 "Trajectory adaptation").

Inputs are what a robot perceives: the segmented point clouds of the skill's objects (the same
observation for every skill of a plan) and the accumulated constraints ``c_acc`` of the skills adapted
before; never meshes, semantic frames or object poses.

* hand-object (pick): the feature trajectory is solved against the observed object's cloud; the poses
  are the TCP set-points. Afterwards ``c_acc[(o, "gripper")] = T_obj_ee``: the adapted grasp (last pose)
  in the object's reference frame, the centroid frame of its observed cloud (the appendix's intermediate
  object frame: identity rotation at the cloud's mean).
* object-object (place / insert / hang of held o' on target o): ``z_q`` places the query frame on the
  observed o' (``ndf_optimize`` on P_o'), which gives ``T_obj_q`` in o''s reference frame; each pose of
  the feature trajectory is solved against P_o (query frame poses ``T_world_q[i]``); the held-object
  constraint turns them into TCP poses, ``T_world_ee[i] = T_world_q[i] @ inv(T_obj_q) @ T_obj_ee``.
  The constraint ``(o', "gripper")`` is removed afterwards.

Trajectories are solved in one batch by default (``mode="batched"``: the key pose -- the last one, where
the contact is made -- from random starts, the demo trajectory moved rigidly onto it as the initial
guess, all poses refined together by Gauss-Newton steps); ``mode="sequential"`` is the paper's
warm-started pose-by-pose optimisation.

Local refinement (``AdaptSettings.local_refine``, object-object skills; not in the paper): the field
places a query frame to about a centimetre, a peg's clearance in its hole is 5 mm. Where the two objects
meet, the demo's own points are registered onto the observed ones (:func:`local_correction`): the
held object's part near the target (its query frame, from four headings, the best registration
winning) and the target's points where they touch (translation only); the query trajectory is then
the demo's moved rigidly onto the corrected key pose. Where the objects touch over many points (a peg in
its hole, a ring on a hook) the key pose first takes the heading the whole demo target registers best at
(:func:`target_heading`: a round hole fixes none), and a key pose the field failed on (descriptor
distance above :data:`FIELD_FAIL_LOSS`) is replaced by the demo relation on the registered target
(:func:`target_registration`, a geometric fallback outside the paper). Where they touch in few points (a
mug set on a cabinet's floor) only the placement's height is corrected: the held object ends as high above
the target's surface under it as the demo's did (:func:`support_correction`; not in the paper either).

Rigid approach (``AdaptSettings.rigid_approach``, hand-object skills; not in the paper): the poses of a
pick before the grasp are the demo's moved rigidly onto the adapted grasp. Refined one by one, the
poses high above the object, where the field says little, drifted tens of degrees in heading and swept
the open hand through the object.

Grasp check (``AdaptSettings.registration_fallback``, hand-object skills; not in the paper): unless the
observed points between the adapted grasp's pads lie as the demo object's lay between the demo's
(:func:`grasp_mismatch` within :data:`GRASP_MISMATCH_OK_M`), the demo grasp registered by the part it
holds (:func:`grasp_registration`: a search over headings and shifts for the pose whose pads hold what
the demo's held, then a local registration of the demo points around the grasp) is a second candidate,
and the one that matches the demo's contact better is taken. The blurry field puts some grasps beside
the object, or on a mug's rim at a point where its heading has the fingers slide along the wall instead
of closing across it, or a handle grasp 2-4 cm off the handle.

Upright prior (``AdaptSettings.dof="xyz_yaw"``, the default): an engineering prior, not part of the
paper. Objects rest upright on a known, level table, so a demo pose's orientation relative to gravity
carries over and shape variation mostly changes where it is and its heading. The hand-object key pose,
the object-object query-frame trajectory and the z_q placement of the query frame on the held object
are then searched as T = [R_z(theta) | t] @ T_demo (the demo pose shifted by the difference of the
observed and demo cloud centroids, turned about the vertical through the observed cloud's mean),
still by minimising the NDF descriptor distance. ``tilt_weight`` lets the trajectory refinement
leave the family (full SE(3)) at a cost on the tilt change; ``dof="se3"`` is the unrestricted
search of the paper.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix, invert_pose, transform_points
from nodtamp.ndf import adapt_trajectory, ndf_optimize
from nodtamp.ndf.descriptor import centroid_frame
from nodtamp.ndf.optimize import DOFS, REFINERS, TRAJECTORY_MODES
from nodtamp.perception import PointCloud
from nodtamp.skills.segmentation import HAND_OBJECT
from nodtamp.skills.skill import GRIPPER, ModelProvider, Skill, default_model_provider, resolve_model

__all__ = [
    "AdaptSettings",
    "AdaptationError",
    "AdaptedSkill",
    "adapt_sequence",
    "adapt_skill",
    "grasp_relation",
]

REFERENCES = ("centroid", "registration")

ConstraintState = dict[tuple[str, str], np.ndarray]


class AdaptationError(NodTampError):
    """A skill cannot be adapted in this state (e.g. an object-object skill without a held object)."""


@dataclass(frozen=True)
class AdaptSettings:
    """ndf-optimize settings: ``mode`` batched / sequential; random starts, iterations of the random-start
    solves and of the trajectory refinement; ``seed`` for the random starts. ``refiner``: the trajectory
    refinement's optimiser, ``gauss_newton`` (default) or ``adam`` (see :func:`nodtamp.ndf.adapt_trajectory`);
    ``refine_iters`` None takes that refiner's default number of steps.

    ``contact_refine`` (hand-object skills): after ndf-optimize, shift the trajectory so the observed
    points between the fingers sit where the demo's did (:func:`contact_shift`). ``rigid_approach``
    (hand-object skills): the trajectory is the demo's moved rigidly onto the adapted key pose (the
    grasp), not each pose as refined on its own (not in the paper; see the module docstring).
    ``registration_fallback`` (hand-object skills): the grasp check of the module docstring.

    ``dof``: ``xyz_yaw`` (default) searches only translations and rotations about the world z axis of
    the demo poses (the upright prior of the module docstring); ``se3`` the full pose. ``tilt_weight``
    (``xyz_yaw`` only): ``None`` keeps the trajectory refinement in the restricted family; a number
    makes it a full SE(3) refinement with that weight on the squared tilt change (rad^2, added to
    the descriptor distance).

    ``reference``: where the ``xyz_yaw`` search starts from -- ``centroid`` (demo poses shifted by the
    difference of the cloud means, every heading tried) or ``registration`` (demo poses moved by the
    rigid registration of the demo cloud onto the observed one); with ``registration`` the answer stays
    within ``yaw_window_deg`` of the registered heading (a bound on the result, not only on the starts).

    ``local_refine`` (object-object skills): after ndf-optimize, register the demo's points where the two
    objects meet onto the observed clouds (:func:`local_correction`) and correct the query frame on the
    held object and the key pose on the target by it; the query trajectory is then the demo's moved
    rigidly onto the corrected key pose (``losses`` stay those of the refined poses). With it, where the
    objects touch over at least ``TOUCH_MIN_POINTS`` demo points: ``target_heading`` turns the key pose to
    the whole target's registered heading (:func:`target_heading`), and ``registration_fallback`` replaces
    a key pose the field failed on by the registered demo relation (:func:`target_registration`); where they
    touch in fewer, the placement's height above the surface under the held object is the demo's
    (:func:`support_correction`).
    """

    mode: str = "batched"
    n_starts: int = 16
    iters: int = 300
    refine_iters: int | None = None
    refiner: str = "gauss_newton"
    seed: int = 0
    dof: str = "xyz_yaw"
    tilt_weight: float | None = None
    reference: str = "centroid"
    yaw_window_deg: float = 45.0
    contact_refine: bool = True
    rigid_approach: bool = True
    local_refine: bool = True
    target_heading: bool = True
    registration_fallback: bool = True

    def __post_init__(self) -> None:
        if self.mode not in TRAJECTORY_MODES:
            raise UnknownNameError("trajectory mode", self.mode, TRAJECTORY_MODES)
        if self.reference not in REFERENCES:
            raise UnknownNameError("adaptation reference", self.reference, REFERENCES)
        if self.dof not in DOFS:
            raise UnknownNameError("pose family (dof)", self.dof, DOFS)
        if self.tilt_weight is not None and not float(self.tilt_weight) >= 0:
            raise InvalidInputError("tilt_weight", self.tilt_weight, "None or a number >= 0")
        if self.refiner not in REFINERS:
            raise UnknownNameError("pose refiner", self.refiner, REFINERS)
        for k in ("n_starts", "iters", "refine_iters"):
            v = getattr(self, k)
            if (v is not None or k != "refine_iters") and int(v) < 1:
                raise InvalidInputError(k, v, "an integer >= 1" + (" or None" if k == "refine_iters" else ""))


@dataclass(frozen=True, eq=False)
class AdaptedSkill:
    """One adapted skill.

    Fields:
        skill: the demo skill; bindings: skill parameter -> scene object name.
        T_world_ee: (K, 4, 4) TCP set-points; losses: (K,) final descriptor distances of the trajectory.
        T_world_query: (K, 4, 4) object-object: the adapted query frame trajectory (on the held object).
        T_world_query0: (4, 4) object-object: the query frame on the observed held object (from z_q);
            query_loss its descriptor distance.
        T_ee_query: (4, 4) object-object: the query frame in the TCP frame the held constraint implies.
        constraints: the accumulated constraints after this skill (``(object, "gripper") -> T_obj_ee``).
        seconds: wall time; mode: batched / sequential.
    """

    skill: Skill
    bindings: dict[str, str]
    T_world_ee: np.ndarray
    losses: np.ndarray
    constraints: ConstraintState
    seconds: float
    mode: str
    T_world_query: np.ndarray | None = None
    T_world_query0: np.ndarray | None = None
    T_ee_query: np.ndarray | None = None
    query_loss: float | None = None
    meta: dict = field(default_factory=dict)

    @property
    def T_world_grasp(self) -> np.ndarray:
        """The last TCP pose (the grasp of a pick, the release pose of a place)."""
        return self.T_world_ee[-1]


def _points(clouds: Mapping[str, PointCloud | np.ndarray], name: str) -> np.ndarray:
    if name not in clouds:
        raise UnknownNameError("observed object", name, clouds)
    c = clouds[name]
    pts = np.asarray(c.points if isinstance(c, PointCloud) else c, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 8:
        raise InvalidInputError(f"cloud of {name!r}", f"shape {pts.shape}", "(N >= 8, 3) points")
    return pts


def _bind(skill: Skill, bindings: Mapping[str, str] | None) -> dict[str, str]:
    b = {p: p for p in skill.params}
    if bindings:
        unknown = set(bindings) - set(skill.params)
        if unknown:
            raise UnknownNameError(f"parameter of skill {skill.label!r}", sorted(unknown)[0], skill.params)
        b.update(bindings)
    return b


def _clean(T: np.ndarray) -> np.ndarray:
    """Poses from the float32 optimiser with their rotations projected back onto SO(3) (float64)."""
    T = np.array(T, dtype=float)
    U, _, Vt = np.linalg.svd(T[..., :3, :3])
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    T[..., :3, :3] = U @ Vt
    T[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return T


def _recentred(
    poses: np.ndarray, demo_cloud: PointCloud | np.ndarray, cloud: np.ndarray, reference: str = "centroid"
) -> np.ndarray:
    """The reference of the ``xyz_yaw`` search: demo poses shifted by (observed - demo) cloud centroid, or
    (``reference="registration"``) moved by the rigid registration of the demo cloud onto the observed one,
    which also carries the object's heading over (the search then stays within ``yaw_window_deg``)."""
    demo_pts = np.asarray(demo_cloud.points if isinstance(demo_cloud, PointCloud) else demo_cloud, dtype=float)
    if reference == "registration":
        from nodtamp.perception import register_clouds

        T, _ = register_clouds(demo_pts, cloud)
        return T @ np.asarray(poses, dtype=float)
    out = np.array(poses, dtype=float)
    out[..., :3, 3] += cloud.mean(0) - demo_pts.mean(0)
    return out


def _solve_trajectory(
    model,
    cloud: np.ndarray,
    Z: np.ndarray,
    query_points: np.ndarray,
    demo_poses: np.ndarray,
    settings: AdaptSettings,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Feature trajectory Z (K, Q*D) -> poses (K, 4, 4), losses (K,) on ``cloud``."""
    res = adapt_trajectory(
        model,
        cloud,
        Z,
        query_points,
        demo_poses=demo_poses,
        mode=settings.mode,
        n_starts=settings.n_starts,
        iters=settings.iters,
        refine_iters=settings.refine_iters,
        refiner=settings.refiner,
        rng=rng,
        dof=settings.dof,
        tilt_weight=settings.tilt_weight,
        yaw_window=_yaw_window(settings),
    )
    return res.poses, res.losses


def _yaw_window(settings: AdaptSettings) -> float | None:
    return float(np.radians(settings.yaw_window_deg)) if settings.reference == "registration" else None


# The region between the Panda's finger pads in the TCP frame (metres): pad half-width (x), half the
# maximum opening (y, the closing axis), pad half-length (z, the approach axis).
FINGER_BOX_M = (0.012, 0.04, 0.012)


def _between_fingers(T_world_ee: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (M, 3) in the TCP frame that lie between the finger pads of a gripper at ``T_world_ee``."""
    local = (np.asarray(points, dtype=float) - T_world_ee[:3, 3]) @ T_world_ee[:3, :3]
    return local[np.all(np.abs(local) <= np.asarray(FINGER_BOX_M), axis=1)]


# grasp_mismatch's truncation (metres): the mismatch of a grasp of nothing is twice it.
GRASP_MISMATCH_TAU_M = 0.005


def grasp_mismatch(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, T_world_ee: np.ndarray, points: np.ndarray,
    tau_m: float = GRASP_MISMATCH_TAU_M,
) -> float:
    """How unlike the demo's a grasp is (metres, 0 .. 2 ``tau_m``): the two-way Chamfer distance, truncated
    at ``tau_m``, between the demo object's points between the finger pads at ``T_demo_ee`` and the
    observed ``points`` (M, 3) between the pads at ``T_world_ee``, both in their TCP frames. A wall held
    across its thickness, as demonstrated, scores 2-3 mm on another mug; the same wall slid along, or air
    (fewer than :data:`CONTACT_MIN_POINTS` points), scores ``2 tau_m``."""
    from scipy.spatial import cKDTree

    demo = _between_fingers(np.asarray(T_demo_ee, dtype=float), demo_points)
    here = _between_fingers(np.asarray(T_world_ee, dtype=float), points)
    if len(here) < CONTACT_MIN_POINTS or len(demo) < CONTACT_MIN_POINTS:
        return 2 * tau_m
    d1, _ = cKDTree(here).query(demo, distance_upper_bound=tau_m)
    d2, _ = cKDTree(demo).query(here, distance_upper_bound=tau_m)
    return float(np.minimum(d1, tau_m).mean() + np.minimum(d2, tau_m).mean())


# A grasp that matches the demo's at least this well (grasp_mismatch, metres) is not checked against the
# registration's: measured on held-out mugs, good field grasps 2.3-2.9 mm, the registration's 2.2-3.7 mm.
GRASP_MISMATCH_OK_M = 0.0025


def _contact_refined(T_demo_ee: np.ndarray, demo_points: np.ndarray, poses: np.ndarray, points: np.ndarray,
                     meta: dict) -> np.ndarray:
    """``poses`` (K, 4, 4) moved by :func:`contact_shift` of their last pose (recorded in ``meta``)."""
    poses = np.array(poses, dtype=float)
    shift = contact_shift(T_demo_ee, demo_points, poses[-1], points)
    if shift is not None:
        poses[:, :3, 3] += shift
        meta["contact_shift_m"] = shift
    return poses


# Points between the finger pads (:func:`_between_fingers`) that make a grasp of something.
CONTACT_MIN_POINTS = 8


def contact_shift(
    T_demo_ee: np.ndarray, demo_points: np.ndarray, T_world_ee: np.ndarray, points: np.ndarray,
    iters: int = 4, min_points: int = CONTACT_MIN_POINTS,
) -> np.ndarray | None:
    """World translation (3,) that puts the observed points between the fingers where the demo had them.

    A local grasp refinement on the perceived cloud after ndf-optimize: in the demo, the points the pads
    closed on had a centroid c_demo in the TCP frame (across the closing axis y and along the approach z);
    the adapted grasp is moved along its own y and z until the observed points between its fingers have
    the same centroid (a few fixed-point steps). The blurry NDF places grasps a centimetre or two off
    the wall they should straddle; the points themselves are sharp. None when either grasp has fewer
    than ``min_points`` points between the fingers (nothing to align).
    """
    demo = _between_fingers(np.asarray(T_demo_ee, dtype=float), demo_points)
    if len(demo) < min_points:
        return None
    c_demo = demo.mean(0)
    T = np.array(T_world_ee, dtype=float)
    total = np.zeros(3)
    for _ in range(iters):
        here = _between_fingers(T, points)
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


# Where two objects meet (metres): the held object's points within LOCAL_RADIUS_M of the target at release,
# and the target's points within TOUCH_RADIUS_M of the held object there, are the regions the placement is
# registered on; the balls compared reach LOCAL_MARGIN_M beyond a region so a part's end that lies a little
# farther out is still in view. Measured on ToolHang stage 1, 12 seeds (peg tip in the query frame / hole in
# the key pose's frame against the ground truth): the held peg's tip to a median 1.5 mm with 5 cm (10 mm
# with 1 cm); the stand's hole laterally to a median 0.3 mm, max 1.5, with 1 cm -- with 5 cm the post's
# sides, seen from one side and of another width than the demo's, pull it a median 8 mm off.
LOCAL_RADIUS_M = 0.05
TOUCH_RADIUS_M = 0.01
LOCAL_MARGIN_M = 0.03
# Corrections beyond these are not refinements but a different answer; ndf-optimize's pose stands then.
MAX_LOCAL_SHIFT_M = 0.05
MAX_LOCAL_TURN_DEG = 45.0
# Registration passes at most (a pass that moves the region less than 0.5 mm ends them).
LOCAL_PASSES = 3
# The target is registered only where the objects touch over at least this many demo points: a mug set
# into a cabinet or a bin touches it in a few points (7 and 15 of 2000), and the ball around those, mostly
# walls of another instance's size, moved it off (measured on MugInsertion: 4 of 20 seeds lost); a peg's
# rim (54) and a hook (120) are what the placement is about.
TOUCH_MIN_POINTS = 20
# The held object's meeting region is registered only when it is at most this fraction of its cloud.
HELD_PART_MAX = 0.5
# A start turned away from ndf-optimize's answer must register this much better (cost ratio) to replace it.
TURN_WIN_RATIO = 0.8
# The turned starts tried for the query frame on the held object (degrees about the vertical).
HELD_TURNS_DEG = (0.0, 90.0, 180.0, 270.0)
# The target-heading search (:func:`target_heading`): headings within HEADING_SPAN_DEG of the field's, every
# HEADING_STEP_DEG; registration costs within HEADING_TIE_RATIO of the best count as a tie. The whole-cloud
# costs of another instance's shape differ little between headings (ToolHang stand: 6.8 mm aligned, 7.8 mm
# at 45 deg off; the noise between neighbouring headings about 0.2 mm), hence the narrow tie.
HEADING_SPAN_DEG = 60.0
HEADING_STEP_DEG = 10.0
HEADING_TIE_RATIO = 0.95
HEADING_POINTS = 600
# A key pose whose descriptor distance (unit-norm features, 0-2) ends above this is taken as the field's
# failure, and the whole-target registration (:func:`target_registration`) replaces it. Measured: found
# key poses 0.10-0.29 (ToolHang insertion, 6 seeds; the hang on a frame observed standing, 2 seeds); the
# hang on a frame seen lying and moved by the plan 0.95-0.98, its ring 8-10 cm off.
FIELD_FAIL_LOSS = 0.6
# Starts (the best of a coarse yaw x shift search) refined by the whole-target registration fallback.
FALLBACK_STARTS = 3


def _local_fits(
    demo_points: np.ndarray,
    region: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
    dof: str,
    turns_deg: tuple[float, ...],
    passes: int = LOCAL_PASSES,
    grid_m: float = 0.02,
) -> list[tuple[int, float, np.ndarray]]:
    """The local registrations behind :func:`local_correction`, one per start that passes its gates:
    ``(index into turns_deg, registration cost, world correction (4, 4))``; ``passes`` and ``grid_m`` (the
    translation search of :func:`nodtamp.perception.register_local`) as there."""
    from nodtamp.perception import register_local

    region = np.asarray(region, dtype=float)
    pts = np.asarray(points, dtype=float)
    if len(region) < 3:
        return []
    radius = float(np.linalg.norm(region - region.mean(0), axis=1).max()) + LOCAL_MARGIN_M
    pivot = pts.mean(0)
    out = []
    for k, turn_deg in enumerate(turns_deg):
        S = _turn_about(np.radians(turn_deg), pivot)
        M = S @ np.asarray(T_new, dtype=float) @ invert_pose(np.asarray(T_demo, dtype=float))
        src = np.asarray(demo_points, dtype=float) @ M[:3, :3].T + M[:3, 3]
        c = M[:3, :3] @ region.mean(0) + M[:3, 3]
        C, cost = np.eye(4), None
        for _ in range(passes):  # the balls are re-cut about the moved region on every pass
            fit = register_local(
                src @ C[:3, :3].T + C[:3, 3], pts, C[:3, :3] @ c + C[:3, 3], radius, dof=dof, grid_m=grid_m
            )
            if fit is None:
                break
            C, cost = fit[0] @ C, fit[1]
            if np.linalg.norm(fit[0][:3, 3]) < 5e-4 and np.allclose(fit[0][:3, :3], np.eye(3), atol=1e-3):
                break
        if cost is None:
            continue
        # How far the region itself moves (a turn about the world origin, or about a far-away pose origin,
        # would read as a large shift).
        shift = np.linalg.norm(C[:3, :3] @ c + C[:3, 3] - c)
        turn = np.degrees(np.arccos(np.clip((np.trace(C[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
        if shift > MAX_LOCAL_SHIFT_M or turn > MAX_LOCAL_TURN_DEG:
            continue
        out.append((k, float(cost), C @ S))
    return out


def _turn_about(angle: float, pivot: np.ndarray) -> np.ndarray:
    """(4, 4) turn by ``angle`` (rad) about the vertical through ``pivot`` (3,)."""
    S = np.eye(4)
    S[:3, :3] = [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    S[:3, 3] = pivot - S[:3, :3] @ pivot
    return S


def _yaw(R: np.ndarray) -> float:
    """Angle (rad, in [-pi, pi]) of a rotation (3, 3) about the vertical: where it turns the x-axis."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def local_correction(
    demo_points: np.ndarray,
    region: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
    dof: str = "xyz_yaw",
    turns_deg: tuple[float, ...] = (0.0,),
) -> np.ndarray | None:
    """World correction ``C`` (4, 4) so that ``C @ T_new`` puts the observed ``points`` (M, 3) where the
    demo's cloud ``demo_points`` (N, 3, world at demo time) was relative to the demo pose ``T_demo``,
    judged on the ball around ``region`` (R, 3; demo points where the objects meet).

    The demo cloud is carried by ``T_new @ inv(T_demo)`` (where ndf-optimize says the demo relation
    lands) and its ball registered locally onto the observation (:func:`nodtamp.perception.register_local`):
    the blurry field finds the right region a centimetre off, the points are sharp -- the object-object
    counterpart of :func:`contact_shift`. ``turns_deg``: also start from ``T_new`` turned by these angles
    about the vertical through the observed cloud's mean (the field can put an elongated object's query
    frame on it the wrong way round); a turned start wins only with a clearly lower registration cost
    (:data:`TURN_WIN_RATIO`). None when there is too little overlap or the correction is larger than
    ``MAX_LOCAL_SHIFT_M`` / ``MAX_LOCAL_TURN_DEG`` from its start.
    """
    fits = _local_fits(demo_points, region, T_demo, T_new, points, dof, turns_deg)
    if not fits:
        return None
    return min(fits, key=lambda f: f[1] if f[0] == 0 else f[1] / TURN_WIN_RATIO)[2]


def target_heading(
    demo_points: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
) -> np.ndarray | None:
    """World correction ``C`` (4, 4) of a key pose's heading on its target: the demo's whole target cloud
    ``demo_points`` (N, 3), carried by the key pose, registered onto the observed target ``points`` (M, 3)
    from headings around ndf-optimize's and from the demo's own heading in the world.

    The field places a pose on a target to a centimetre but its heading about the vertical only to tens
    of degrees where the shape near the contact says nothing about it (measured on ToolHang, 6 seeds: the
    frame in its stand 10-63 deg off the demo relation -- a round peg in a round hole -- which left the
    hook beyond the arm's reach; the registration cost of the 5 cm about the hole is flat in heading).
    The whole target does fix it, up to its symmetry (a square stand's four sides). The headings are
    tried every :data:`HEADING_STEP_DEG` within :data:`HEADING_SPAN_DEG` of the field's (translation-only
    registrations), the best polished with its heading free; among headings that register about equally
    well (costs within :data:`HEADING_TIE_RATIO`) the one nearest the demo's world heading is taken -- the
    demonstrator reached the next skill from there. None when no start registers within the gates of
    :func:`local_correction`.
    """
    rng = np.random.default_rng(0)
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    # Headings are told apart by the whole shape; a subsample keeps each of the starts cheap.
    if len(demo_points) > HEADING_POINTS:
        demo_points = demo_points[rng.choice(len(demo_points), HEADING_POINTS, replace=False)]
    if len(points) > HEADING_POINTS:
        points = points[rng.choice(len(points), HEADING_POINTS, replace=False)]
    R_demo, R_new = np.asarray(T_demo, dtype=float)[:3, :3], np.asarray(T_new, dtype=float)[:3, :3]
    # The key poses are searched as the demo's turned about the vertical, so R_new @ R_demo^T is such a turn.
    to_demo = -float(np.degrees(_yaw(R_new @ R_demo.T)))
    grid = np.arange(-HEADING_SPAN_DEG, HEADING_SPAN_DEG + 1e-9, HEADING_STEP_DEG)
    turns = (to_demo, *(float(t) for t in grid))
    fits = _local_fits(demo_points, demo_points, T_demo, T_new, points, "xyz", turns, passes=1, grid_m=0.0)
    if not fits:
        return None
    best = min(f[1] for f in fits)

    def off_demo(C: np.ndarray) -> float:
        return abs(_yaw(C[:3, :3] @ R_new @ R_demo.T))

    chosen = min((f for f in fits if f[1] * HEADING_TIE_RATIO <= best), key=lambda f: off_demo(f[2]))[2]
    polish = _local_fits(demo_points, demo_points, T_demo, chosen @ T_new, points, "xyz_yaw", (0.0,))
    return polish[0][2] @ chosen if polish else chosen


def target_registration(
    demo_points: np.ndarray,
    T_demo: np.ndarray,
    points: np.ndarray,
) -> np.ndarray | None:
    """A key pose (4, 4) from the demo relation on the registered target: the demo's whole target cloud
    ``demo_points`` (N, 3) registered onto the observed ``points`` (M, 3) -- the best
    :data:`FALLBACK_STARTS` of a coarse search over headings and shifts
    (:func:`nodtamp.perception.coarse_register`), each refined locally (``xyz_yaw``), the lowest cost
    polished -- and ``T_demo`` carried by that transform. None when no start registers within the gates
    of :func:`local_correction`.

    The fallback for a key pose the field got wholly wrong: a frame seen lying on the table and moved by
    the plan into its stand shows other sides than the standing frame of the demo, and the field put the
    tool's ring 8-10 cm below the hook and turned half round (ToolHang, 3 seeds; with the frame observed
    standing, 5-7 mm and 2-4 deg). Shape differences between instances stay unadapted here, which is why it
    is only the fallback.
    """
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    from nodtamp.perception import coarse_register

    T_demo = np.asarray(T_demo, dtype=float)
    fits = []
    for _, M in coarse_register(demo_points, points, keep=FALLBACK_STARTS):
        T_start = M @ T_demo
        fits += [(T_start, f) for f in _local_fits(
            demo_points, demo_points, T_demo, T_start, points, "xyz_yaw", (0.0,), passes=2, grid_m=0.0
        )]
    if not fits:
        return None
    T_start, (_, _, C) = min(fits, key=lambda f: f[1][1])
    T_best = C @ T_start
    polish = _local_fits(demo_points, demo_points, T_demo, T_best, points, "xyz_yaw", (0.0,))
    return polish[0][2] @ T_best if polish else T_best


# The grasp registration's coarse search (:func:`grasp_registration`): headings about the vertical through
# the observed cloud's mean, and shifts of the aligned means (metres; heights differ most between
# instances, a handle sits higher on a taller mug); then the demo points within GRASP_REGION_M of the demo
# TCP are registered locally. Measured (/tmp scripts, against ground truth): on the 9 held-out MugPicking
# mugs' handle picks 1.0-7.5 mm and 1.8-6.6 deg (the best coarse grasp alone 1.4-9.1 mm, 4-23 deg; a
# 3 cm region 0.9-8.9 mm); the whole-mug registration (:func:`target_registration`) put 2 of 9 (the
# field's failures there) 86-108 mm off -- a mug's body fixes no heading, its starts' costs within 1 %.
# On ToolHang's tool (seeds 0-9) 2-3.5 mm across the bar and 1.0-1.7 deg, 1.8-10.6 mm along it (a 3 cm
# region: up to 18 mm; the whole-tool registration 2-12 mm), in 0.5-1.6 s (the whole registration 7-12 s).
GRASP_SEARCH_TURNS_DEG = tuple(range(0, 360, 10))
GRASP_SEARCH_DZ_M = (-0.02, -0.01, 0.0, 0.01, 0.02)
GRASP_SEARCH_DXY_M = (-0.015, 0.0, 0.015)
GRASP_REGION_M = 0.05
# Coarse candidates within this fraction of the lowest mismatch tie (rim headings on TableClear seeds 5,
# 14, 15: the demo's heading 2-5 % above the lowest; the next handle heading on MugPicking seed 0 11 %).
GRASP_TIE_RATIO = 0.1


def grasp_registration(T_demo_ee: np.ndarray, demo_points: np.ndarray, points: np.ndarray) -> np.ndarray | None:
    """The demo grasp ``T_demo_ee`` (4, 4) placed on the observed object ``points`` (M, 3) where its pads
    hold what the demo's held in ``demo_points`` (N, 3): every heading and shift of the coarse search
    (``GRASP_SEARCH_*``) carries the demo grasp, contact-shifted (:func:`contact_shift`), and is scored by
    :func:`grasp_mismatch`; the best one's demo region around the grasp is then registered onto the
    observed points (``xyz_yaw``, :func:`local_correction`'s gates). Returns the TCP pose (4, 4), or None
    when no heading holds anything between the pads.

    The second candidate of the grasp check: it matches the part that is grasped, where the registration
    of a whole mug's body leaves the handle's heading free."""
    T_demo_ee = np.asarray(T_demo_ee, dtype=float)
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    mu_d, mu_p = demo_points.mean(0), points.mean(0)

    def scored(turn_deg: float, shift: tuple[float, float, float]) -> tuple[float, float, np.ndarray]:
        M = np.eye(4)
        M[:3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(turn_deg)]))
        M[:3, 3] = mu_p + shift - M[:3, :3] @ mu_d
        T = M @ T_demo_ee
        moved = contact_shift(T_demo_ee, demo_points, T, points)
        if moved is not None:
            T[:3, 3] += moved
        return grasp_mismatch(T_demo_ee, demo_points, T, points), turn_deg, T

    # Headings x heights first, then the horizontal shifts about the best three headings only (a tenth of
    # the evaluations of the full grid; on the 9 held-out mugs the same answers).
    first = sorted((scored(t, (0.0, 0.0, dz)) for t in GRASP_SEARCH_TURNS_DEG for dz in GRASP_SEARCH_DZ_M),
                   key=lambda c: c[0])
    turns = list(dict.fromkeys(c[1] for c in first))[:3]
    second = [scored(t, (dx, dy, dz)) for t in turns for dx in GRASP_SEARCH_DXY_M for dy in GRASP_SEARCH_DXY_M
              for dz in GRASP_SEARCH_DZ_M if dx or dy]
    # A rim is the same all round: its headings score within a few per cent of each other, and the lowest
    # is any rim point -- on TableClear seeds 14-15 one 85 deg round from the demo's, whose place had no
    # IK. Ties go to the demo's own heading (the turn nearest 0), as in :func:`target_heading`.
    lowest = min(c[0] for c in first + second)
    ties = [c for c in first + second if c[0] <= lowest * (1.0 + GRASP_TIE_RATIO)]
    mis, _, T_best = min(ties, key=lambda c: (abs((c[1] + 180.0) % 360.0 - 180.0), c[0]))
    if mis >= 2 * GRASP_MISMATCH_TAU_M:  # nothing between the pads at any heading
        return None
    region = _near(demo_points, T_demo_ee[:3, 3][None], GRASP_REGION_M)
    # No translation grid after the ICP: the contact shift that follows centres the pads.
    fits = _local_fits(demo_points, region, T_demo_ee, T_best, points, "xyz_yaw", (0.0,), grid_m=0.0)
    return fits[0][2] @ T_best if fits else T_best


def _near(points: np.ndarray, others: np.ndarray, radius: float) -> np.ndarray:
    """Rows of ``points`` (N, 3) within ``radius`` of any of ``others`` (M, 3)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.asarray(others, dtype=float)).query(np.asarray(points, dtype=float))
    return np.asarray(points)[d <= radius]


# The support-height correction (:func:`support_height`): the target's points under the held object (within
# its footprint's 90th-percentile radius + SUPPORT_GROW_M about its centre, from SUPPORT_BELOW_M below its
# lowest point to SUPPORT_ABOVE_M above it), binned by height every SUPPORT_BIN_M; the fullest bin, with at
# least SUPPORT_MIN_POINTS points, is the surface. It applies where the demo set the held object down, at
# most SUPPORT_GAP_MAX_M above such a surface, and moves the placement by at most SUPPORT_MAX_SHIFT_M. A
# mug the demo dropped into a bin from 12 mm is no such case: there the height matters little, and raising
# TableClear seed 13's second mug 11.6 mm to the demo's drop (the field had it 0.5 mm above the floor) left
# it caught on the fingers.
# Measured on MugInsertion seeds 0, 2, 4, 15 (a /tmp probe against ground truth): the cabinet's inner floor
# found at 12.0 mm above its base on every seed (true 12.0) from 50-98 points (the demo's from 112); the
# field's release heights 2.9-14.9 mm above the stowed pose became 4.1-5.0 mm -- the demo's own release 4.6
# mm above the floor. A mug's rim clears the cabinet's top slab by 15 mm at the stowed pose, the insertion
# lifts it 1 cm, so the field's 10-15 mm had the rim catch the slab's front edge on seeds 2, 4 and 15.
SUPPORT_GROW_M = 0.06
SUPPORT_BELOW_M = 0.03
SUPPORT_ABOVE_M = 0.01
SUPPORT_BIN_M = 0.002
SUPPORT_MIN_POINTS = 10
SUPPORT_GAP_MAX_M = 0.008
SUPPORT_MAX_SHIFT_M = 0.03
# The held object's bottom: this percentile of its points' heights (robust to a stray low point).
BOTTOM_PERCENTILE = 0.5


def support_height(target_points: np.ndarray, held_points: np.ndarray) -> tuple[float, float] | None:
    """(surface z, held bottom z) in metres: the horizontal surface of ``target_points`` (N, 3, world)
    under ``held_points`` (M, 3, world, the held object where a placement puts it) and the held object's
    bottom height (``BOTTOM_PERCENTILE`` of its heights); None when no surface holds ``SUPPORT_MIN_POINTS``
    (see the ``SUPPORT_*`` constants)."""
    P = np.asarray(target_points, dtype=float)
    H = np.asarray(held_points, dtype=float)
    bottom = float(np.percentile(H[:, 2], BOTTOM_PERCENTILE))
    centre = H[:, :2].mean(axis=0)
    radius = float(np.percentile(np.linalg.norm(H[:, :2] - centre, axis=1), 90)) + SUPPORT_GROW_M
    z = P[(np.linalg.norm(P[:, :2] - centre, axis=1) < radius)
          & (P[:, 2] > bottom - SUPPORT_BELOW_M) & (P[:, 2] < bottom + SUPPORT_ABOVE_M), 2]
    if len(z) < SUPPORT_MIN_POINTS:
        return None
    # A horizontal surface is a peak of the heights; walls inside the window spread over all of them.
    bins = np.floor((z - z.min()) / SUPPORT_BIN_M).astype(int)
    counts = np.bincount(bins)
    peak = int(np.argmax(counts))
    if counts[peak] < SUPPORT_MIN_POINTS:
        return None
    on = z[np.abs(z - (z.min() + (peak + 0.5) * SUPPORT_BIN_M)) <= SUPPORT_BIN_M]
    return float(np.median(on)), bottom


def support_correction(
    demo_held: np.ndarray,
    demo_target: np.ndarray,
    T_demo_release: np.ndarray,
    held: np.ndarray,
    target: np.ndarray,
    T_release: np.ndarray,
) -> float | None:
    """Vertical shift (m) of a placement so the held object ends as high above the target's supporting
    surface as the demo's did: ``T_demo_release`` / ``T_release`` (4, 4) carry the held clouds
    ``demo_held`` / ``held`` (N, 3, world, as observed before the pick) to where the demo let go and where
    the adapted placement lets go; ``demo_target`` / ``target`` (M, 3) are the target clouds.

    For a held object set down inside a container it touches in a few points (a mug on a cabinet's floor),
    where the registration of :func:`local_correction` has nothing to hold on to: the field puts the
    placement a centimetre or more too high or low, and a container's opening leaves less than that (not
    in the paper; measured figures at the ``SUPPORT_*`` constants). None when the demo did not set it down
    (let go within ``SUPPORT_GAP_MAX_M`` of a surface), no surface is seen under the adapted placement, or
    the shift would exceed ``SUPPORT_MAX_SHIFT_M``."""
    demo = support_height(demo_target, transform_points(T_demo_release, demo_held))
    if demo is None:
        return None
    gap = demo[1] - demo[0]
    if not -SUPPORT_BIN_M <= gap <= SUPPORT_GAP_MAX_M:
        return None
    new = support_height(target, transform_points(T_release, held))
    if new is None:
        return None
    dz = new[0] + gap - new[1]
    return dz if abs(dz) <= SUPPORT_MAX_SHIFT_M else None


def grasp_relation(T_world_ee: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """``T_obj_ee``: a TCP pose in the reference frame (centroid frame) of an observed object cloud."""
    return invert_pose(centroid_frame(cloud)) @ np.asarray(T_world_ee, dtype=float)


def adapt_skill(
    skill: Skill,
    clouds: Mapping[str, PointCloud | np.ndarray],
    bindings: Mapping[str, str] | None = None,
    constraints: Mapping[tuple[str, str], np.ndarray] | None = None,
    *,
    model_provider: ModelProvider | None = None,
    settings: AdaptSettings | None = None,
    rng: np.random.Generator | None = None,
) -> AdaptedSkill:
    """Algorithm 1 for one skill (see the module docstring).

    Args:
        skill: a demo skill from the library.
        clouds: observed object name -> PointCloud (or (N, 3) world-frame points).
        bindings: skill parameter -> observed object name (default: the same names).
        constraints: accumulated constraints of the skills adapted before (not modified; the updated
            state is ``AdaptedSkill.constraints``). An object-object skill needs ``(held, "gripper")``.
        model_provider: category -> NDFModel (default ``nodtamp.ndf.load_model``).
        settings: ``AdaptSettings``; rng: random starts (default from ``settings.seed``).
    """
    t0 = time.perf_counter()
    settings = settings or AdaptSettings()
    provider = model_provider or default_model_provider
    rng = rng if rng is not None else np.random.default_rng(settings.seed)
    b = _bind(skill, bindings)
    c_acc: ConstraintState = {k: np.array(v, dtype=float) for k, v in (constraints or {}).items()}

    if skill.mode == HAND_OBJECT:
        obj = b[skill.params[0]]
        P = _points(clouds, obj)
        model = resolve_model(provider, skill.feature_category, skill.label)
        demo_traj = _recentred(skill.traj, skill.clouds[skill.params[0]], P, settings.reference)
        poses, losses = _solve_trajectory(model, P, skill.features, skill.query_points, demo_traj, settings, rng)
        poses = _clean(poses)
        if settings.rigid_approach:
            # Each pose refined on its own drifts in heading where the hand is far above the object (the
            # field says little there): measured 26-54 deg between the first and the last pose on 4 of 16
            # picks, an open hand sweeping through the object on its way down (ToolHang seed 5: the tool
            # pushed 65 mm). The demo's approach moved rigidly onto the key pose keeps the line.
            poses = poses[-1] @ invert_pose(skill.traj[-1]) @ skill.traj
        meta: dict = {}
        demo_o = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
        def refined(poses: np.ndarray, meta: dict) -> np.ndarray:
            return _contact_refined(skill.traj[-1], demo_o, poses, P, meta) if settings.contact_refine else poses

        poses = refined(poses, meta)
        if settings.registration_fallback:
            # The field's grasp is checked against a second candidate, the demo grasp on the registered
            # object cloud, and the one whose pads hold the observed points as the demo's held its object's
            # wins (:func:`grasp_mismatch`). The field puts a grasp beside the object, or on a mug's rim a
            # quarter turn round from where its heading fits the wall (closing axis 50-85 deg off the wall's
            # normal on 7 of 20 TableClear picks, seeds 0-17: the fingers slide along the wall).
            mis = grasp_mismatch(skill.traj[-1], demo_o, poses[-1], P)
            T_reg = grasp_registration(skill.traj[-1], demo_o, P) if mis > GRASP_MISMATCH_OK_M else None
            if T_reg is not None:
                reg_meta: dict = {}
                reg = refined(T_reg @ invert_pose(skill.traj[-1]) @ skill.traj, reg_meta)
                mis_reg = grasp_mismatch(skill.traj[-1], demo_o, reg[-1], P)
                meta["grasp_mismatch_m"] = {"field": mis, "registration": mis_reg}
                if mis_reg < mis:
                    poses, meta = reg, {**reg_meta, "grasp_registration": T_reg,
                                        "grasp_mismatch_m": meta["grasp_mismatch_m"]}
        c_acc[(obj, GRIPPER)] = grasp_relation(poses[-1], P)
        return AdaptedSkill(skill, b, poses, losses, c_acc, time.perf_counter() - t0, settings.mode, meta=meta)

    held, target = b[skill.params[0]], b[skill.params[1]]
    if (held, GRIPPER) not in c_acc:
        raise AdaptationError(
            f"skill {skill.label!r} needs {held!r} in the hand: no ({held!r}, 'gripper') constraint among "
            f"{sorted(c_acc)}; adapt its pick first"
        )
    T_obj_ee = c_acc.pop((held, GRIPPER))
    P_h, P_t = _points(clouds, held), _points(clouds, target)
    model_h = resolve_model(provider, skill.categories[skill.params[0]], skill.label)
    model_t = resolve_model(provider, skill.feature_category, skill.label)
    q = ndf_optimize(
        model_h,
        P_h,
        skill.z_q,
        skill.query_points_q,
        n_starts=settings.n_starts,
        iters=settings.iters,
        rng=rng,
        dof=settings.dof,
        reference_pose=_recentred(skill.T_world_query0, skill.clouds[skill.params[0]], P_h, settings.reference),
        yaw_window=_yaw_window(settings),
    )
    T_world_q0 = _clean(q.best_pose)
    meta: dict = {}
    demo_h = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
    demo_t = np.asarray(skill.clouds[skill.params[1]].points, dtype=float)
    if settings.local_refine:
        # The demo's meeting regions: its held points near the target at release, the target's touching them.
        release = skill.T_world_query[-1] @ invert_pose(skill.T_world_query0)
        held_release = demo_h @ release[:3, :3].T + release[:3, 3]
        near_h = _near(held_release, demo_t, LOCAL_RADIUS_M)
        near_t = _near(demo_t, held_release, TOUCH_RADIUS_M)
        near_h = (near_h - release[:3, 3]) @ release[:3, :3]  # back to the held object on the demo table
        # Only a part is registered locally: where the whole held object meets the target (a mug inside a
        # cabinet), registering the demo's whole object onto another instance turns it by their difference
        # in shape -- rigid registration of different shapes, which the field is there to avoid (measured
        # on MugInsertion: 2 of 4 seeds lost).
        C = None
        if 0 < len(near_h) <= HELD_PART_MAX * len(demo_h):
            C = local_correction(
                demo_h, near_h, skill.T_world_query0, T_world_q0, P_h, settings.dof, HELD_TURNS_DEG
            )
            if C is None and settings.registration_fallback and float(q.best_loss) > FIELD_FAIL_LOSS:
                # The field did not find the query frame on the held object, and its answer is beyond the
                # local correction's reach (ToolHang seed 3: descriptor distance 0.89, the frame planned
                # 70 mm off in its stand): the demo's whole held object registered onto the observed one
                # places it instead, refined where the objects meet. Only then: a high distance alone is
                # common where the correction succeeds (held mugs and tools 0.2-0.9, measured on 20 seeds).
                T_reg = target_registration(demo_h, skill.T_world_query0, P_h)
                if T_reg is not None:
                    T_world_q0 = T_reg
                    meta["held_registration"] = T_reg
                    C = local_correction(
                        demo_h, near_h, skill.T_world_query0, T_world_q0, P_h, settings.dof, HELD_TURNS_DEG
                    )
        if C is not None:
            T_world_q0 = C @ T_world_q0
            meta["held_correction"] = C
    T_obj_q = invert_pose(centroid_frame(P_h)) @ T_world_q0
    T_ee_q = invert_pose(T_obj_ee) @ T_obj_q
    demo_q = _recentred(skill.T_world_query, demo_t, P_t, settings.reference)
    poses, losses = _solve_trajectory(model_t, P_t, skill.features, skill.query_points, demo_q, settings, rng)
    T_world_query = _clean(poses)
    if settings.local_refine and len(near_t) >= TOUCH_MIN_POINTS:
        T_demo_key = skill.T_world_query[-1]
        T_key = T_world_query[-1]
        H = None
        if settings.registration_fallback and float(losses[-1]) > FIELD_FAIL_LOSS:
            # The field did not find the demo's feature on this target: take the key pose from the whole
            # target's registration and refine that instead.
            T_reg = target_registration(demo_t, T_demo_key, P_t)
            if T_reg is not None:
                T_key = T_reg
                meta["target_registration"] = T_reg
        elif settings.target_heading:
            # The heading from the whole target, then the position from where the objects touch,
            # translation only: that is often round (a hole's rim), fixing no heading.
            H = target_heading(demo_t, T_demo_key, T_key, P_t)
            if H is not None:
                T_key = H @ T_key
                meta["target_heading"] = H
        C = local_correction(demo_t, near_t, T_demo_key, T_key, P_t, "xyz")
        if C is not None:
            T_key = C @ T_key
            meta["target_correction"] = C
        if H is not None or C is not None or "target_registration" in meta:
            # The registered key pose is good to a few mm; the poses before it, each refined on its own,
            # carry the field's noise of the same size, which tilts a short insertion's line by many
            # degrees. The demo's motion moved rigidly onto the key pose keeps the line straight.
            T_world_query = T_key @ invert_pose(T_demo_key) @ skill.T_world_query
    elif settings.local_refine:
        # A held object set into a container it touches in few points: only its height above the surface
        # it rests on is corrected (:func:`support_correction`).
        dz = support_correction(demo_h, demo_t, release, P_h, P_t, T_world_query[-1] @ invert_pose(T_world_q0))
        if dz is not None:
            T_world_query = T_world_query.copy()
            T_world_query[:, 2, 3] += dz
            meta["support_shift_m"] = dz
    T_world_ee = T_world_query @ invert_pose(T_ee_q)
    return AdaptedSkill(
        skill,
        b,
        T_world_ee,
        losses,
        c_acc,
        time.perf_counter() - t0,
        settings.mode,
        T_world_query=T_world_query,
        T_world_query0=T_world_q0,
        T_ee_query=T_ee_q,
        query_loss=q.best_loss,
        meta=meta,
    )


def adapt_sequence(
    steps: Iterable[tuple[Skill, Mapping[str, str] | None]],
    clouds: Mapping[str, PointCloud | np.ndarray],
    constraints: Mapping[tuple[str, str], np.ndarray] | None = None,
    **kwargs,
) -> list[AdaptedSkill]:
    """Adapt a chain of (skill, bindings), threading the accumulated constraints (e.g. pick -> insert)."""
    out: list[AdaptedSkill] = []
    state = dict(constraints or {})
    for skill, bindings in steps:
        a = adapt_skill(skill, clouds, bindings, state, **kwargs)
        state = a.constraints
        out.append(a)
    return out
