"""Trajectory adaptation: a demo's feature trajectory Z (K, Q*D) adapted to a new cloud, all poses at once.

``batched`` solves the key pose from random starts, carries the demo trajectory rigidly onto it and
refines all K poses together in one batch (much faster on a CPU than one optimisation per pose);
``sequential`` is the paper's reference, each pose warm-started from the previous solution.
"""

from __future__ import annotations

import dataclasses
import enum
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from nodtamp.digest import digest
from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.geometry import compose, invert_pose
from nodtamp.ndf.descriptor import DescriptorField, weights_version
from nodtamp.ndf.gauss_newton import GAUSS_NEWTON_ITERS, gauss_newton_poses
from nodtamp.ndf.model import NDFModel
from nodtamp.ndf.optimize import (
    OptimizeResult,
    check_refiner,
    check_targets,
    optimize_poses,
    same_minimum,
    solve_field,
    within_yaw_window,
)
from nodtamp.ndf.poses import WORLD_UP, check_dof, random_start_poses, yaw_start_poses

TRAJECTORY_MODES = ("batched", "sequential")


class OtherPoses(str, enum.Enum):
    """How a batched adaptation gets the poses other than the key pose: ``REFINED``, each refined toward its
    own feature (Algorithm 1); ``RIGID``, the demo's poses carried rigidly onto the refined key pose -- for a
    caller that replaces them so anyway (a pick's rigid approach, a placement's registered key pose), which
    then refines one pose instead of K. Every pose is refined as if alone
    (:func:`~nodtamp.ndf.gauss_newton.gauss_newton_poses`), so the key pose is the same either way."""

    REFINED = "refined"
    RIGID = "rigid"

    @classmethod
    def parse(cls, value: str | OtherPoses) -> OtherPoses:
        try:
            return cls(value)
        except ValueError:
            raise UnknownNameError("other poses", value, tuple(m.value for m in cls)) from None

# Adam steps of a trajectory refinement (the paper's gradient-descent reference).
ADAM_REFINE_ITERS = 150
# Largest turn (rad) of a trajectory refinement about the key pose it starts from, with a yaw window.
REFINE_MAX_TURN_RAD = float(np.radians(10.0))


# Random-start solves kept per model (keyed by a digest of its inputs): a planner asking for the next minimum
# of a key pose (``rank`` 1, 2, ...) gets the distinct minima of the solve it already ran, not a rerun.
LOCALIZE_CACHE_SIZE = 16
_LOCALIZE_CACHE: weakref.WeakKeyDictionary[NDFModel, OrderedDict] = weakref.WeakKeyDictionary()
# Adapted trajectories kept per model (see :func:`adapt_trajectory`, ``cached``).
TRAJECTORY_CACHE_SIZE = 32
_TRAJECTORY_CACHE: weakref.WeakKeyDictionary[NDFModel, OrderedDict] = weakref.WeakKeyDictionary()


def clear_localize_cache() -> None:
    """Forget every kept random-start localisation and adapted trajectory (for timings: a repeat with the
    same seed would hit them)."""
    _LOCALIZE_CACHE.clear()
    _TRAJECTORY_CACHE.clear()


class NoMinimumError(NodTampError):
    """The random-start solve found fewer distinct minima than the rank asked for."""

    def __init__(self, rank: int, found: int):
        self.rank, self.found = int(rank), int(found)
        super().__init__(f"no minimum of rank {rank}: the starts found {found} distinct minima (ranks 0-{found - 1})")


@dataclass(frozen=True)
class TrajectoryResult:
    """An adapted trajectory: poses (K, 4, 4) T_world_query, losses (K,), seconds taken.

    localize_seconds is the part spent on the random-start solve that both modes share (the key
    pose for ``batched``, the first pose for ``sequential``); the rest is adapting the trajectory.
    """

    poses: np.ndarray
    losses: np.ndarray
    seconds: float
    mode: str
    localize_seconds: float = 0.0


def adapt_trajectory(model: NDFModel, cloud: np.ndarray, target_zs: np.ndarray, query_points: np.ndarray, *,
                     demo_poses: np.ndarray | None = None, mode: str = "batched", key_index: int = -1,
                     n_starts: int = 16, iters: int = 300, refine_iters: int | None = None,
                     rng: np.random.Generator | None = None, rotation: str = "axis_angle",
                     dof: str = "se3", tilt_weight: float | None = None, axis=WORLD_UP,
                     yaw_window: float | None = None, refiner: str | None = None,
                     localize_refiner: str = "adam", cached: bool = True, rank: int = 0,
                     others: str | OtherPoses = OtherPoses.REFINED) -> TrajectoryResult:
    """Adapt a feature trajectory Z (K, Q*D) to a new cloud: poses (K, 4, 4) T_world_query.

    ``batched`` (default): solve the key pose (where contact happens, ``key_index``) from random
    starts, move the demo trajectory rigidly onto it as the initial guess, then refine all K poses
    together in one batch. Without ``demo_poses`` every pose starts from the key solution.
    ``sequential`` (the paper's reference): the first pose from random starts, then each pose
    warm-started from the previous solution, one optimisation per pose.

    ``dof="xyz_yaw"`` (needs ``demo_poses``): the random-start solve searches translations and
    rotations about the world ``axis`` applied to the demo pose (see :func:`ndf_optimize`; the demo
    poses should already sit near ``cloud``, e.g. shifted by the difference of the cloud centroids,
    since the yaw starts turn them about the cloud's mean). The refinement then stays in that
    family (``tilt_weight=None``), or is a full SE(3) refinement penalised by ``tilt_weight`` times
    the squared tilt change from the restricted solution (``0``: unpenalised). In ``sequential`` mode
    pose k starts from the previous solution's yaw and translation applied to demo pose k.
    ``se3`` (default): unrestricted, ``tilt_weight`` unused.

    ``refiner``: how the poses are refined after the localisation -- ``gauss_newton``
    (:func:`gauss_newton_poses`, ``refine_iters`` steps, default :data:`GAUSS_NEWTON_ITERS`) or
    ``adam`` (:func:`optimize_poses`, default 150 steps). Default: Gauss-Newton for ``batched``, Adam
    for ``sequential``, the paper's gradient-descent reference. Either refiner serves either mode.
    ``localize_refiner``: the fine stage of the one random-start localisation (``fine_refiner`` of
    :func:`solve_field`); Adam by default in both modes.

    ``cached`` (default): the cloud's encoding from the per-process cache and the folded decoder path
    (:meth:`DescriptorField.build`), and the answer itself kept by a digest of every input and the random
    generator's state (a hit leaves the generator where the solve would have): a planner that adapts the
    same skill on the same cloud twice (a look-ahead, then the step) solves once. False encodes afresh by
    the reference path and keeps nothing (the same poses up to float32 round-off; for checks).

    ``rank``: which distinct minimum of the random-start solve the trajectory is built on (0: the best;
    1: the next distinct one, ...; :meth:`OptimizeResult.minima`), for a planner that found the best one
    infeasible. Raises :class:`NoMinimumError` when the starts found no more distinct minima than ``rank``.

    ``others`` (:class:`OtherPoses`, ``batched`` with ``demo_poses`` only): ``rigid`` refines the key pose alone
    and carries the demo's other poses rigidly onto it (their losses are the descriptor distances there).
    """
    others = OtherPoses.parse(others)
    if others is OtherPoses.RIGID and (mode != "batched" or demo_poses is None):
        raise InvalidInputError("others", others.value, "'refined', or 'rigid' in batched mode with demo_poses")
    kw = dict(demo_poses=demo_poses, mode=mode, key_index=key_index, n_starts=n_starts, iters=iters,
              refine_iters=refine_iters, rotation=rotation, dof=dof, tilt_weight=tilt_weight, axis=axis,
              yaw_window=yaw_window, refiner=refiner, localize_refiner=localize_refiner, rank=rank,
              others=others.value)
    if not cached:
        return _adapt_trajectory(model, cloud, target_zs, query_points, rng=rng, cached=False, **kw)
    t_start = time.perf_counter()
    rng = rng or np.random.default_rng(0)
    key = digest(np.asarray(cloud), np.asarray(target_zs), np.asarray(query_points),
                 *(np.asarray(v) if k == "demo_poses" and v is not None else v for k, v in kw.items()),
                 rng.bit_generator.state, weights_version(model))
    cache = _TRAJECTORY_CACHE.setdefault(model, OrderedDict())
    hit = cache.get(key)
    if hit is not None:
        cache.move_to_end(key)
        res, rng.bit_generator.state = hit
        return dataclasses.replace(res, poses=res.poses.copy(), losses=res.losses.copy(),
                                   seconds=time.perf_counter() - t_start, localize_seconds=0.0)
    res = _adapt_trajectory(model, cloud, target_zs, query_points, rng=rng, cached=True, **kw)
    cache[key] = (dataclasses.replace(res, poses=res.poses.copy(), losses=res.losses.copy()), rng.bit_generator.state)
    while len(cache) > TRAJECTORY_CACHE_SIZE:
        cache.popitem(last=False)
    return res


def _adapt_trajectory(model: NDFModel, cloud: np.ndarray, target_zs: np.ndarray, query_points: np.ndarray, *,
                      demo_poses: np.ndarray | None, mode: str, key_index: int, n_starts: int, iters: int,
                      refine_iters: int | None, rng: np.random.Generator | None, rotation: str, dof: str,
                      tilt_weight: float | None, axis, yaw_window: float | None, refiner: str | None,
                      localize_refiner: str, cached: bool, rank: int, others: str) -> TrajectoryResult:
    """:func:`adapt_trajectory`, computed."""
    if mode not in TRAJECTORY_MODES:
        raise UnknownNameError("trajectory mode", mode, TRAJECTORY_MODES)
    check_dof(dof)
    refiner = refiner or ("gauss_newton" if mode == "batched" else "adam")
    check_refiner(refiner)
    check_refiner(localize_refiner)
    if refine_iters is None:
        refine_iters = GAUSS_NEWTON_ITERS if refiner == "gauss_newton" else ADAM_REFINE_ITERS
    if not isinstance(rank, (int, np.integer)) or rank < 0:
        raise InvalidInputError("rank", rank, "an integer >= 0 (0: the best minimum)")
    rng = rng or np.random.default_rng(0)
    t_start = time.perf_counter()
    field = DescriptorField.build(model, cloud, query_points, cached=cached)
    Z = check_targets(target_zs, field.dim, len(np.atleast_2d(np.asarray(target_zs))))
    K = Z.shape[0]
    if demo_poses is not None:
        demo_poses = np.asarray(demo_poses, dtype=float)
        if demo_poses.shape != (K, 4, 4):
            raise InvalidInputError("demo_poses", f"shape {demo_poses.shape}", f"({K}, 4, 4), one per feature")
    elif dof == "xyz_yaw":
        raise InvalidInputError("demo_poses", None, "the demo poses whose tilt dof='xyz_yaw' keeps")
    restricted = dof == "xyz_yaw"
    if restricted and tilt_weight is None:
        # With a yaw window the heading is known to within it: the refinement fits each pose locally and
        # must not re-localise (measured on the cabinet insertion: refinement alone turned a key pose
        # found 10 deg from the registration's heading to 49 deg).
        max_turn = None if yaw_window is None else min(REFINE_MAX_TURN_RAD, yaw_window)
        refine = dict(dof="xyz_yaw", axis=axis, max_turn=max_turn)
    else:
        refine = dict(dof="se3", axis=axis, tilt_weight=float(tilt_weight or 0.0))
    if refiner == "adam":
        refine["rotation"] = rotation

    def refined(init: np.ndarray, z: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        if refiner == "gauss_newton":
            return gauss_newton_poses(field, z, init, refine_iters, **refine)
        return optimize_poses(field, z, init, refine_iters, **refine)

    def localize(k: int) -> OptimizeResult:
        if restricted:
            starts = yaw_start_poses(np.asarray(cloud), demo_poses[k], n_starts, rng, axis, yaw_window=yaw_window)
        else:
            starts = random_start_poses(np.asarray(cloud), n_starts, rng)
        res = solve_field(field, Z[k : k + 1].expand(n_starts, -1), starts, iters, rotation, dof=dof, axis=axis,
                          max_turn=yaw_window if restricted else None, yaw_anchor=demo_poses[k] if restricted else None,
                          fine_refiner=localize_refiner)
        return within_yaw_window(res, demo_poses[k], yaw_window, axis) if restricted else res

    def cached_localize(k: int) -> OptimizeResult:
        """:func:`localize`, kept by its inputs and the random generator's state (a hit leaves the generator
        where the solve would have), so the same call with another ``rank`` reuses it."""
        if not cached:
            return localize(k)
        cache = _LOCALIZE_CACHE.setdefault(model, OrderedDict())
        demo_k = None if demo_poses is None else demo_poses[k]
        key = digest(np.asarray(cloud), Z[k], field.query_points, demo_k,
                                n_starts, iters, rotation, dof, axis, yaw_window, localize_refiner,
                                rng.bit_generator.state, weights_version(model))
        hit = cache.get(key)
        if hit is not None:
            cache.move_to_end(key)
            rng.bit_generator.state = hit[1]
            return hit[0]
        res = localize(k)
        cache[key] = (res, rng.bit_generator.state)
        while len(cache) > LOCALIZE_CACHE_SIZE:
            cache.popitem(last=False)
        return res

    def solve_from_random_starts(k: int) -> np.ndarray:
        res = cached_localize(k)
        if rank == 0:
            return res.best_pose
        order = res.minima()
        if rank >= len(order):
            raise NoMinimumError(rank, len(order))
        minima[:] = [res.poses[i] for i in order]
        return res.poses[order[rank]]

    def trajectory(init: np.ndarray, key: int) -> tuple[np.ndarray, np.ndarray]:
        """Poses (K, 4, 4) and losses (K,) from ``init`` (K, 4, 4): all refined, or the key pose alone."""
        if others == OtherPoses.REFINED.value:
            return refined(init, Z)
        T, loss = refined(init[key : key + 1], Z[key : key + 1])
        poses = compose(T[0] @ invert_pose(demo_poses[key]), demo_poses)
        poses[key] = T[0]
        with torch.no_grad():
            losses = (field(torch.as_tensor(poses, dtype=torch.float32)) - Z).norm(dim=-1).double().numpy()
        losses[key] = loss[0]
        return poses, losses

    minima: list[np.ndarray] = []  # rank > 0: the distinct minima of the key pose's solve, best first
    if mode == "batched":
        key = key_index % K
        T_key = solve_from_random_starts(key)
        t_localized = time.perf_counter()
        for r in range(rank, max(rank, len(minima) - 1) + 1):
            T_key = minima[r] if minima else T_key
            init = np.tile(T_key, (K, 1, 1)) if demo_poses is None else compose(
                T_key @ invert_pose(demo_poses[key]), demo_poses)
            poses, losses = trajectory(init, key)
            # A next minimum that the refinement carries back into the best one's basin is the best again.
            if not minima or not same_minimum(poses[key], minima[0]):
                break
        else:
            raise NoMinimumError(rank, rank)
    else:
        out_poses, out_losses = [], []
        prev = solve_from_random_starts(0)
        t_localized = time.perf_counter()
        for k in range(K):
            if restricted and k > 0:
                prev = out_poses[-1] @ invert_pose(demo_poses[k - 1]) @ demo_poses[k]
            p, l = refined(prev[None], Z[k : k + 1])
            prev = p[0]
            out_poses.append(p[0])
            out_losses.append(l[0])
        poses, losses = np.stack(out_poses), np.array(out_losses)
    return TrajectoryResult(poses=poses, losses=losses, seconds=time.perf_counter() - t_start, mode=mode,
                            localize_seconds=t_localized - t_start)
