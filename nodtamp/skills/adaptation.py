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

Every step outside the paper (the upright prior of the pose search, the grasp corrections of a pick, the
local refinement and registrations of a placement) is a flag of ``AdaptSettings.corrections``
(:class:`~nodtamp.skills.corrections.Corrections`, documented there); ``Corrections.off()`` is the paper's
method alone. Each adapted skill records which corrections fired and were taken (``corrections_used``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose
from nodtamp.ndf import NoMinimumError, OtherPoses, adapt_trajectory, ndf_optimize
from nodtamp.ndf.descriptor import centroid_frame
from nodtamp.perception import PointCloud, register_clouds
from nodtamp.skills.adapted_skill import AdaptationError, AdaptedSkill, AdaptSettings, ConstraintState
from nodtamp.skills.corrections import Correction, CorrectionLog
from nodtamp.skills.grasp_correction import correct_grasp
from nodtamp.skills.modes import GRIPPER, HAND_OBJECT
from nodtamp.skills.placement_correction import (
    correct_held_frame,
    correct_placement,
    key_corrections_on,
    meeting_regions,
    tight_placement,
)
from nodtamp.skills.skill import ModelProvider, Skill, default_model_provider, resolve_model

__all__ = [
    "AdaptSettings",
    "AdaptationError",
    "AdaptedSkill",
    "adapt_sequence",
    "adapt_skill",
    "bind_parameters",
    "grasp_relation",
    "observed_points",
]

def observed_points(clouds: Mapping[str, PointCloud | np.ndarray], name: str) -> np.ndarray:
    """The observed cloud of object ``name`` as (N >= 8, 3) float world points (a PointCloud or an array)."""
    if name not in clouds:
        raise UnknownNameError("observed object", name, clouds)
    c = clouds[name]
    pts = np.asarray(c.points if isinstance(c, PointCloud) else c, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 8:
        raise InvalidInputError(f"cloud of {name!r}", f"shape {pts.shape}", "(N >= 8, 3) points")
    return pts


def bind_parameters(skill: Skill, bindings: Mapping[str, str] | None) -> dict[str, str]:
    """Skill parameter -> observed object name: ``bindings`` over the default of each parameter's own name."""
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
    rank: int = 0,
    rigid: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Feature trajectory Z (K, Q*D) -> poses (K, 4, 4), losses (K,) on ``cloud``, built on the ``rank``-th
    distinct minimum of the key pose (AdaptationError when there is none). ``rigid`` (batched mode only): the
    key pose refined alone, the others the demo's carried onto it (:class:`~nodtamp.ndf.OtherPoses`)."""
    try:
        res = adapt_trajectory(
            model, cloud, Z, query_points, demo_poses=demo_poses, mode=settings.mode, n_starts=settings.n_starts,
            iters=settings.iters, refine_iters=settings.refine_iters, refiner=settings.refiner, rng=rng,
            dof=settings.corrections.dof, tilt_weight=settings.tilt_weight, yaw_window=_yaw_window(settings),
            rank=rank, others=OtherPoses.RIGID if rigid else OtherPoses.REFINED,
        )
    except NoMinimumError as e:
        raise AdaptationError(str(e)) from None
    return res.poses, res.losses


def _yaw_window(settings: AdaptSettings) -> float | None:
    return float(np.radians(settings.yaw_window_deg)) if settings.reference == "registration" else None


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
    rank: int = 0,
    next_skill: Skill | None = None,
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
        rank: the distinct minimum of the key pose's random-start solve the trajectory is built on (0: the
            best, Algorithm 1; 1, 2, ...: the next ones, recorded as the ``next_minimum`` correction);
            AdaptationError when the starts found no such minimum.
        next_skill: for a pick, the skill the plan runs next on the picked object (its placement), if
            known: before a tight placement the grasp check takes the registration's grasp at any lead
            (``Corrections.grasp_take_margin_m``).
    """
    t0 = time.perf_counter()
    settings = settings or AdaptSettings()
    provider = model_provider or default_model_provider
    rng = rng if rng is not None else np.random.default_rng(settings.seed)
    b = bind_parameters(skill, bindings)
    c_acc: ConstraintState = {k: np.array(v, dtype=float) for k, v in (constraints or {}).items()}
    log = CorrectionLog(settings.corrections)
    if settings.corrections.upright_prior:
        log.taken(Correction.UPRIGHT_PRIOR)
    if rank:
        log.taken(Correction.NEXT_MINIMUM, rank=rank)
    if skill.mode != HAND_OBJECT:
        return _adapt_object_object(skill, clouds, b, c_acc, provider, settings, rng, log, t0, rank)
    before_tight = next_skill is not None and tight_placement(next_skill, settings.corrections)
    return _adapt_hand_object(skill, clouds, b, c_acc, provider, settings, rng, log, t0, rank, before_tight)


def _adapt_hand_object(
    skill: Skill,
    clouds: Mapping[str, PointCloud | np.ndarray],
    b: dict[str, str],
    c_acc: ConstraintState,
    provider: ModelProvider,
    settings: AdaptSettings,
    rng: np.random.Generator,
    log: CorrectionLog,
    t0: float,
    rank: int = 0,
    before_tight: bool = False,
) -> AdaptedSkill:
    """Algorithm 1, hand-object: ``T_world_ee[i] = ndf-optimize(P_o, z_i)``, then ``c_acc[(o, gripper)]``."""
    obj = b[skill.params[0]]
    P = observed_points(clouds, obj)
    model = resolve_model(provider, skill.feature_category, skill.label)
    demo_traj = _recentred(skill.traj, skill.clouds[skill.params[0]], P, settings.reference)
    # The rigid approach moves the demo's approach onto the key pose: the other poses need no refinement.
    rigid = settings.corrections.rigid_approach and settings.mode == "batched"
    poses, losses = _solve_trajectory(model, P, skill.features, skill.query_points, demo_traj, settings, rng, rank,
                                      rigid=rigid)
    poses = _clean(poses)
    demo_o = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
    poses, meta = correct_grasp(skill.traj, demo_o, poses, P, settings.corrections, log, others_refined=not rigid,
                                before_tight=before_tight)
    c_acc[(obj, GRIPPER)] = grasp_relation(poses[-1], P)
    return AdaptedSkill(skill, b, poses, losses, c_acc, time.perf_counter() - t0, settings.mode, meta=meta,
                        corrections_used=log.uses())


def _adapt_object_object(
    skill: Skill,
    clouds: Mapping[str, PointCloud | np.ndarray],
    b: dict[str, str],
    c_acc: ConstraintState,
    provider: ModelProvider,
    settings: AdaptSettings,
    rng: np.random.Generator,
    log: CorrectionLog,
    t0: float,
    rank: int = 0,
) -> AdaptedSkill:
    """Algorithm 1, object-object: ``T_world_q0 = ndf-optimize(P_o', z_q)`` on the held object, the query
    trajectory ``T_world_q[i] = ndf-optimize(P_o, z_i)`` on the target, ``T_world_ee[i] = T_world_q[i] @
    inv(T_obj_q) @ T_obj_ee`` by the held constraint, which is then removed from ``c_acc``."""
    c = settings.corrections
    held, target = b[skill.params[0]], b[skill.params[1]]
    if (held, GRIPPER) not in c_acc:
        raise AdaptationError(
            f"skill {skill.label!r} needs {held!r} in the hand: no ({held!r}, 'gripper') constraint among "
            f"{sorted(c_acc)}; adapt its pick first"
        )
    T_obj_ee = c_acc.pop((held, GRIPPER))
    P_h, P_t = observed_points(clouds, held), observed_points(clouds, target)
    model_h = resolve_model(provider, skill.categories[skill.params[0]], skill.label)
    model_t = resolve_model(provider, skill.feature_category, skill.label)
    reference_q0 = _recentred(skill.T_world_query0, skill.clouds[skill.params[0]], P_h, settings.reference)
    query = ndf_optimize(model_h, P_h, skill.z_q, skill.query_points_q, n_starts=settings.n_starts,
                         iters=settings.iters, rng=rng, dof=c.dof, reference_pose=reference_q0,
                         yaw_window=_yaw_window(settings))
    meta: dict = {}
    meeting = meeting_regions(skill, c)
    T_world_q0 = correct_held_frame(skill, meeting, _clean(query.best_pose), P_h, query.best_loss, c, log, meta)
    T_obj_q = invert_pose(centroid_frame(P_h)) @ T_world_q0
    T_ee_q = invert_pose(T_obj_ee) @ T_obj_q
    demo_q = _recentred(skill.T_world_query, skill.clouds[skill.params[1]], P_t, settings.reference)
    # Where a correction of the key pose may take the placement over (and then moves the demo's motion rigidly
    # onto it), the key pose is refined first and the whole trajectory only if none did.
    key_first = meeting is not None and key_corrections_on(c) and settings.mode == "batched"
    rng_state = rng.bit_generator.state
    poses, losses = _solve_trajectory(model_t, P_t, skill.features, skill.query_points, demo_q, settings, rng, rank,
                                      rigid=key_first)
    whole, rng_after = None, rng.bit_generator.state
    if key_first:

        def whole() -> tuple[np.ndarray, np.ndarray]:
            rng.bit_generator.state = rng_state  # the same solve, its localisation kept (a cache hit)
            p, l_ = _solve_trajectory(model_t, P_t, skill.features, skill.query_points, demo_q, settings, rng, rank)
            rng.bit_generator.state = rng_after
            return _clean(p), l_

    T_world_query, losses = correct_placement(skill, meeting, _clean(poses), losses, T_world_q0, P_h, P_t, c, log,
                                              meta, whole=whole)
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
        query_loss=query.best_loss,
        meta=meta,
        corrections_used=log.uses(),
    )


def adapt_sequence(
    steps: Iterable[tuple[Skill, Mapping[str, str] | None]],
    clouds: Mapping[str, PointCloud | np.ndarray],
    constraints: Mapping[tuple[str, str], np.ndarray] | None = None,
    **kwargs,
) -> list[AdaptedSkill]:
    """Adapt a chain of (skill, bindings), threading the accumulated constraints (e.g. pick -> insert); a
    pick is told the skill after it (``next_skill``)."""
    out: list[AdaptedSkill] = []
    state = dict(constraints or {})
    steps = list(steps)
    for i, (skill, bindings) in enumerate(steps):
        following = steps[i + 1][0] if i + 1 < len(steps) and skill.mode == HAND_OBJECT else None
        a = adapt_skill(skill, clouds, bindings, state, next_skill=following, **kwargs)
        state = a.constraints
        out.append(a)
    return out
