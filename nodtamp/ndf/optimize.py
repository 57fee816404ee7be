"""ndf-optimize: argmin over SE(3) of ||z - psi(T | P)||, many starts in one batch.

Every start is one row of a batch, so one forward/backward pass of the decoder serves all of them; on a
CPU the per-call overhead of small networks dominates. The search is coarse to fine: Adam on a subset
of the query points finds the basins, the best starts are then refined on every point (by Adam here or
by :func:`nodtamp.ndf.gauss_newton.gauss_newton_poses`). Pose families and start poses are in
:mod:`nodtamp.ndf.poses`; trajectories in :mod:`nodtamp.ndf.trajectory`. Gradients are taken for the pose
variables alone (the field's weights are fixed) and stepped by :class:`PoseAdam`, ``torch.optim.Adam``'s
update without its one-off set-up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry_torch import (
    axis_angle_to_matrix_torch,
    make_pose_torch,
    matrix_to_rot6d_torch,
    rot6d_to_matrix_torch,
)
from nodtamp.ndf.descriptor import DescriptorField
from nodtamp.ndf.gauss_newton import gauss_newton_poses
from nodtamp.ndf.model import NDFModel
from nodtamp.ndf.poses import (
    ROTATIONS,
    WORLD_UP,
    check_dof,
    random_start_poses,
    unit_axis,
    yaw_offsets,
    yaw_start_poses,
)

REFINERS = ("gauss_newton", "adam")
# Two solutions of one ndf-optimize call closer than this (query frame origins, and relative rotation) are
# one minimum: a grasp 2 cm or 30 degrees away from another is another grasp.
MINIMA_DISTANCE_M = 0.02
MINIMA_TURN_DEG = 30.0


def same_minimum(T_a: np.ndarray, T_b: np.ndarray, min_distance_m: float = MINIMA_DISTANCE_M,
                 min_turn_deg: float = MINIMA_TURN_DEG) -> bool:
    """Whether two poses (4, 4) are one minimum: within ``min_distance_m`` (metres) and ``min_turn_deg``
    (degrees of relative rotation) of each other, as :meth:`OptimizeResult.minima` tells minima apart."""
    cos_turn = (np.trace(T_a[:3, :3].T @ T_b[:3, :3]) - 1.0) / 2.0
    return bool(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) < min_distance_m
                and cos_turn > np.cos(np.radians(min_turn_deg)))


@dataclass(frozen=True)
class OptimizeResult:
    """All starts of one ndf-optimize call. poses (S, 4, 4) T_world_query; losses (S,) final distances.

    ``admissible`` (S,) bool, optional: the results the best is chosen among (a yaw window's bound, see
    :func:`ndf_optimize`); the best of all when none is admissible or it is None.
    """

    poses: np.ndarray
    losses: np.ndarray
    admissible: np.ndarray | None = None

    @property
    def best_index(self) -> int:
        if self.admissible is not None and np.any(self.admissible):
            idx = np.flatnonzero(self.admissible)
            return int(idx[np.argmin(self.losses[idx])])
        return int(np.argmin(self.losses))

    @property
    def best_pose(self) -> np.ndarray:
        return self.poses[self.best_index]

    def minima(self, min_distance_m: float = MINIMA_DISTANCE_M, min_turn_deg: float = MINIMA_TURN_DEG
               ) -> np.ndarray:
        """Indices of the distinct minima, best (lowest loss) first, starting with :attr:`best_index`.

        Starts that ended within ``min_distance_m`` (metres, of the query frame origin) and
        ``min_turn_deg`` (degrees of relative rotation) of a better one found the same minimum and are
        left out. Only admissible results count when any is admissible (as for :attr:`best_index`).
        """
        idx = np.arange(len(self.losses))
        if self.admissible is not None and np.any(self.admissible):
            idx = np.flatnonzero(self.admissible)
        idx = idx[np.argsort(self.losses[idx], kind="stable")]
        kept: list[int] = []
        for i in idx:
            if not any(same_minimum(self.poses[i], self.poses[j], min_distance_m, min_turn_deg) for j in kept):
                kept.append(int(i))
        return np.asarray(kept, dtype=int)

    @property
    def best_loss(self) -> float:
        return float(self.losses[self.best_index])


def check_targets(target_z: np.ndarray | torch.Tensor, dim: int, batch: int) -> torch.Tensor:
    z = torch.as_tensor(np.asarray(target_z) if not isinstance(target_z, torch.Tensor) else target_z,
                        dtype=torch.float32)
    if z.ndim == 1:
        z = z.unsqueeze(0)
    if z.ndim != 2 or z.shape[1] != dim:
        raise InvalidInputError("target_z", f"shape {tuple(z.shape)}",
                                f"({dim},) or (B, {dim}) for this model and query point set")
    if not torch.isfinite(z).all():
        raise InvalidInputError("target_z", "NaN or inf values", "a finite descriptor")
    if z.shape[0] not in (1, batch):
        raise InvalidInputError("target_z", f"{z.shape[0]} rows", f"1 or {batch} (one per start)")
    return z.expand(batch, -1)


def check_refiner(refiner: str) -> None:
    if refiner not in REFINERS:
        raise UnknownNameError("pose refiner", refiner, REFINERS)


class PoseAdam:
    """Adam (Kingma and Ba) over a few pose tensors, each with its own step size per call.

    The update of ``torch.optim.Adam`` (betas 0.9 / 0.999, eps 1e-8, no weight decay), the same float32
    operations in the same order, without its per-process set-up: the first ``torch.optim`` optimiser
    of a process imports ``torch._dynamo`` (about 2 s here), paid by every planning run.
    """

    BETA1, BETA2, EPS = 0.9, 0.999, 1e-8

    def __init__(self, params: list[torch.Tensor]):
        self.params = params
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]
        self.steps = 0

    @torch.no_grad()
    def step(self, grads: tuple[torch.Tensor, ...], lrs: list[float]) -> None:
        """One update of every parameter by its gradient in ``grads``, with step size ``lrs[i]``."""
        self.steps += 1
        b1, b2 = self.BETA1, self.BETA2
        bias_correction1 = 1 - b1 ** float(self.steps)
        bias_correction2_sqrt = (1 - b2 ** float(self.steps)) ** 0.5
        for p, g, m, v, lr in zip(self.params, grads, self.exp_avg, self.exp_avg_sq, lrs, strict=True):
            m.lerp_(g, 1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            denom = (v.sqrt() / bias_correction2_sqrt).add_(self.EPS)
            p.addcdiv_(m, denom, value=-(lr / bias_correction1))


def optimize_poses(field: DescriptorField, targets: torch.Tensor, init_poses: np.ndarray, iters: int,
                   lr_translation: float = 0.004, lr_rotation: float = 0.04, rotation: str = "axis_angle", *,
                   dof: str = "se3", axis=WORLD_UP, tilt_weight: float = 0.0,
                   max_turn: float | None = None, yaw_anchor: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Gradient descent from each init pose (B, 4, 4) toward its target (B, D); returns poses, losses.

    Adam with cosine-decayed step sizes (metres, radians per step): large steps find the basin,
    small ones settle in it. ``rotation``: ``axis_angle`` optimises a rotation vector w with
    R = exp(w) R0 (w starts at 0), ``6d`` optimises Zhou et al.'s continuous 6D representation.

    ``dof``: ``se3`` (all six degrees of freedom) or ``xyz_yaw``: the position and one angle theta of a
    rotation about the fixed world ``axis``, R = R_axis(theta) R0 -- the direction of ``axis`` seen
    from the query frame (its tilt) stays exactly that of the init pose (``rotation`` is then unused).
    ``tilt_weight`` (``se3`` only): adds ``tilt_weight * |R^T a - R0^T a|^2`` (about the squared tilt
    change in radians) to the objective, a soft version of the same prior. Returned losses are the
    descriptor distances alone. ``max_turn`` (rad, ``xyz_yaw`` only): every pose ends within that turn
    of ``yaw_anchor`` (4, 4) (default: its own init pose) -- theta is a tanh of the free variable,
    centred so that it starts at 0 -- so a coarse-to-fine solve stays in the same window.
    """
    if rotation not in ROTATIONS:
        raise UnknownNameError("rotation parametrisation", rotation, ROTATIONS)
    check_dof(dof)
    init = torch.as_tensor(np.asarray(init_poses), dtype=torch.float32)
    R0, t0 = init[:, :3, :3], init[:, :3, 3]
    a = torch.as_tensor(unit_axis(axis), dtype=torch.float32)
    t = t0.clone().requires_grad_(True)
    if dof == "xyz_yaw":
        rot = torch.zeros(len(init), 1, requires_grad=True)
    elif rotation == "axis_angle":
        rot = torch.zeros(len(init), 3, requires_grad=True)
    else:
        rot = matrix_to_rot6d_torch(R0).clone().requires_grad_(True)
    opt = PoseAdam([t, rot])
    base_lrs = [lr_translation, lr_rotation]
    up0 = R0.transpose(1, 2) @ a  # the axis in each init query frame, (B, 3)
    if dof == "xyz_yaw" and max_turn is not None:
        W = float(max_turn)
        phi0 = np.zeros(len(init)) if yaw_anchor is None else yaw_offsets(np.asarray(init_poses), yaw_anchor, axis)
        c = torch.as_tensor(-np.clip(phi0, -0.999 * W, 0.999 * W), dtype=torch.float32)[:, None]
        shift = torch.atanh(-c / W)  # u = 0 gives theta = 0

        def turn(u: torch.Tensor) -> torch.Tensor:  # theta in [-W - phi0, W - phi0]
            return c + W * torch.tanh(u / W + shift)
    else:

        def turn(u: torch.Tensor) -> torch.Tensor:
            return u

    def rotations() -> torch.Tensor:
        if dof == "xyz_yaw":
            return axis_angle_to_matrix_torch(turn(rot) * a) @ R0
        return axis_angle_to_matrix_torch(rot) @ R0 if rotation == "axis_angle" else rot6d_to_matrix_torch(rot)

    def pose() -> torch.Tensor:
        return make_pose_torch(rotations(), t)

    penalise = dof == "se3" and tilt_weight > 0
    for i in range(iters):
        scale = 0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * i / max(iters, 1)))
        R = rotations()
        loss = (field(make_pose_torch(R, t)) - targets).norm(dim=-1)
        if penalise:
            loss = loss + tilt_weight * ((R.transpose(1, 2) @ a) - up0).pow(2).sum(-1)
        # Gradients of the pose variables only: the field's weights are fixed here.
        grads = torch.autograd.grad(loss.sum(), [t, rot])
        opt.step(grads, [base * scale for base in base_lrs])
    with torch.no_grad():
        T = pose()
        losses = (field(T) - targets).norm(dim=-1)
    return T.double().numpy(), losses.double().numpy()


def within_yaw_window(result: OptimizeResult, reference_pose: np.ndarray, yaw_window: float | None,
                      axis=WORLD_UP) -> OptimizeResult:
    """``result`` whose best is chosen among the poses turned at most ``yaw_window`` (rad) from the
    reference: the window bounds the answer, not only where the starts are."""
    if yaw_window is None:
        return result
    ok = np.abs(yaw_offsets(result.poses, reference_pose, axis)) <= yaw_window + 2e-3  # float32 steps
    return OptimizeResult(poses=result.poses, losses=result.losses, admissible=ok)


def subset_field(field: DescriptorField, targets: torch.Tensor, idx: np.ndarray
                 ) -> tuple[DescriptorField, torch.Tensor]:
    """The same field on a subset of its query points, with the targets restricted to match.

    Descriptors are per-point unit vectors scaled by 1/sqrt(Q); a subset rescales by sqrt(Q/Q').
    """
    Q, D = field.query_points.shape[0], field.model.descriptor_dim
    sub = field.with_query_points(field.query_points[idx])
    z = targets.reshape(targets.shape[0], Q, D)[:, idx].flatten(1) * (Q / len(idx)) ** 0.5
    return sub, z


def ndf_optimize(model: NDFModel, cloud: np.ndarray, target_z: np.ndarray, query_points: np.ndarray, *,
                 n_starts: int = 16, iters: int = 300, init_poses: np.ndarray | None = None,
                 rng: np.random.Generator | None = None, rotation: str = "axis_angle",
                 coarse_points: int = 64, keep: int = 4, fine_fraction: float = 0.4,
                 dof: str = "se3", reference_pose: np.ndarray | None = None, axis=WORLD_UP,
                 yaw_window: float | None = None, fine_refiner: str = "adam", cached: bool = True) -> OptimizeResult:
    """argmin_T ||target_z - psi(T | cloud)|| from ``n_starts`` random starts (or ``init_poses``) at once.

    cloud: (N, 3) metres, world frame. target_z: (Q*D,) descriptor (from :func:`descriptor`).
    query_points: (Q, 3) in the query frame. Returns every start's pose T_world_query and loss.

    Coarse to fine: all starts descend on a random subset of ``coarse_points`` query points
    (cheap: most starts only need to find their basin) for ``(1 - fine_fraction) * iters`` steps;
    the ``keep`` best then continue on every query point for the rest. Set ``coarse_points=0``
    for a single stage on all points. Losses are always the full descriptor distance. The fine stage is
    Adam (``fine_refiner="adam"``, default, ``fine_fraction * iters`` steps) or Gauss-Newton
    (``"gauss_newton"``, :data:`GAUSS_NEWTON_ITERS` steps, see :func:`gauss_newton_poses`). Measured on
    the 9 held-out mugs (16 starts, 300 steps), both give the same handle and rim transfers and
    upright mug-in-cabinet placements; Adam's longer fine stage is better on the frame-in-stand SE(3)
    search (median 14.7 mm / 14.9 deg against 17.5 mm / 19.0 deg), hence the default.

    ``dof="xyz_yaw"`` searches the restricted family T = [R_axis(theta) | t] @ ``reference_pose``
    (translation and a rotation about the fixed world ``axis``, default +z): an engineering prior for
    objects that rest upright on a known support, whose query pose keeps its tilt relative to gravity.
    Random starts are :func:`yaw_start_poses` of ``reference_pose`` (required unless ``init_poses``
    are given, whose rotations are then the bases). ``se3`` (default): the unrestricted search.
    ``cached``: see :meth:`DescriptorField.build` (False: the reference path, for checks).
    """
    check_dof(dof)
    field = DescriptorField.build(model, cloud, query_points, cached=cached)
    if init_poses is None:
        if n_starts < 1:
            raise InvalidInputError("n_starts", n_starts, "an integer >= 1")
        rng = rng or np.random.default_rng(0)
        if dof == "xyz_yaw":
            if reference_pose is None:
                raise InvalidInputError("reference_pose", None, "a (4, 4) pose whose tilt dof='xyz_yaw' keeps")
            init_poses = yaw_start_poses(np.asarray(cloud), reference_pose, n_starts, rng, axis,
                                         yaw_window=yaw_window)
        else:
            init_poses = random_start_poses(np.asarray(cloud), n_starts, rng)
    init_poses = np.asarray(init_poses, dtype=float).reshape(-1, 4, 4)
    targets = check_targets(target_z, field.dim, len(init_poses))
    bounded = dof == "xyz_yaw" and yaw_window is not None and reference_pose is not None
    res = solve_field(field, targets, init_poses, iters, rotation, coarse_points, keep, fine_fraction,
                      dof=dof, axis=axis, max_turn=yaw_window if bounded else None,
                      yaw_anchor=reference_pose if bounded else None, fine_refiner=fine_refiner)
    if bounded:
        res = within_yaw_window(res, reference_pose, yaw_window, axis)
    return res


def solve_field(field: DescriptorField, targets: torch.Tensor, init_poses: np.ndarray, iters: int,
                rotation: str = "axis_angle", coarse_points: int = 64, keep: int = 4,
                fine_fraction: float = 0.4, *, dof: str = "se3", axis=WORLD_UP,
                max_turn: float | None = None, yaw_anchor: np.ndarray | None = None,
                fine_refiner: str = "adam") -> OptimizeResult:
    """:func:`ndf_optimize` on an already encoded field; targets (S, Q*D), init_poses (S, 4, 4);
    ``max_turn``, ``yaw_anchor``: see :func:`optimize_poses`. ``fine_refiner``: the fine stage on every
    query point is Adam for ``fine_fraction * iters`` steps (``adam``, default) or
    :func:`gauss_newton_poses` (:data:`GAUSS_NEWTON_ITERS` steps); the coarse stage is always Adam,
    which finds basins from far away where a Gauss-Newton step is not to be trusted."""
    check_refiner(fine_refiner)
    S = len(init_poses)
    Q = field.query_points.shape[0]
    kw = dict(rotation=rotation, dof=dof, axis=axis, max_turn=max_turn, yaw_anchor=yaw_anchor)
    if coarse_points and coarse_points < Q and S > keep:
        n_fine = int(round(iters * fine_fraction))
        idx = np.random.default_rng(0).choice(Q, coarse_points, replace=False)
        coarse, z_coarse = subset_field(field, targets, idx)
        poses, _ = optimize_poses(coarse, z_coarse, init_poses, iters - n_fine, **kw)
        with torch.no_grad():
            full = (field(torch.as_tensor(poses, dtype=torch.float32)) - targets).norm(dim=-1).numpy()
        best = np.argsort(full)[:keep]
        if fine_refiner == "gauss_newton":
            fine_poses, fine_losses = gauss_newton_poses(field, targets[best], poses[best], dof=dof, axis=axis,
                                                         max_turn=max_turn, yaw_anchor=yaw_anchor)
        else:
            fine_poses, fine_losses = optimize_poses(field, targets[best], poses[best], n_fine, **kw)
        losses = full.astype(float)
        poses[best], losses[best] = fine_poses, fine_losses
        return OptimizeResult(poses=poses, losses=losses)
    poses, losses = optimize_poses(field, targets, init_poses, iters, **kw)
    return OptimizeResult(poses=poses, losses=losses)
