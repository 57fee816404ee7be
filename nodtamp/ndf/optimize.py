"""ndf-optimize: argmin over SE(3) of ||z - psi(T | P)||, many starts in one batch; trajectory adaptation.

Every start (or trajectory pose) is one row of a batch, so one forward/backward pass of the
decoder serves all of them; on a CPU the per-call overhead of small networks dominates, which is
why batching a trajectory is much faster than optimising its poses one after another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import (
    axis_angle_to_matrix,
    axis_angle_to_matrix_torch,
    compose,
    invert_pose,
    make_pose_torch,
    matrix_to_rot6d_torch,
    random_rotation,
    rot6d_to_matrix_torch,
)
from nodtamp.ndf.descriptor import DescriptorField
from nodtamp.ndf.model import NDFModel

ROTATIONS = ("axis_angle", "6d")
TRAJECTORY_MODES = ("batched", "sequential")
REFINERS = ("gauss_newton", "adam")
DOFS = ("se3", "xyz_yaw")
WORLD_UP = (0.0, 0.0, 1.0)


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

    @property
    def best_loss(self) -> float:
        return float(self.losses[self.best_index])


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


def _check_targets(target_z: np.ndarray | torch.Tensor, dim: int, batch: int) -> torch.Tensor:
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


def _check_dof(dof: str) -> None:
    if dof not in DOFS:
        raise UnknownNameError("pose family (dof)", dof, DOFS)


def _check_refiner(refiner: str) -> None:
    if refiner not in REFINERS:
        raise UnknownNameError("pose refiner", refiner, REFINERS)


def _unit_axis(axis) -> np.ndarray:
    a = np.asarray(axis, dtype=float).reshape(3)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n < 1e-9:
        raise InvalidInputError("axis", axis, "a non-zero 3-vector (the fixed world axis)")
    return a / n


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
    _check_dof(dof)
    init = torch.as_tensor(np.asarray(init_poses), dtype=torch.float32)
    R0, t0 = init[:, :3, :3], init[:, :3, 3]
    a = torch.as_tensor(_unit_axis(axis), dtype=torch.float32)
    t = t0.clone().requires_grad_(True)
    if dof == "xyz_yaw":
        rot = torch.zeros(len(init), 1, requires_grad=True)
    elif rotation == "axis_angle":
        rot = torch.zeros(len(init), 3, requires_grad=True)
    else:
        rot = matrix_to_rot6d_torch(R0).clone().requires_grad_(True)
    opt = torch.optim.Adam([{"params": [t], "lr": lr_translation}, {"params": [rot], "lr": lr_rotation}])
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
        for group, base in zip(opt.param_groups, base_lrs, strict=True):
            group["lr"] = base * scale
        R = rotations()
        loss = (field(make_pose_torch(R, t)) - targets).norm(dim=-1)
        if penalise:
            loss = loss + tilt_weight * ((R.transpose(1, 2) @ a) - up0).pow(2).sum(-1)
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    with torch.no_grad():
        T = pose()
        losses = (field(T) - targets).norm(dim=-1)
    return T.double().numpy(), losses.double().numpy()


# Forward-difference steps of the Gauss-Newton Jacobian (metres, radians): small against the field's
# length scale (centimetres) and far above float32 round-off of the descriptor.
GN_STEP_M = 1e-3
GN_STEP_RAD = 1e-2
# Largest step of one Gauss-Newton update (metres, radians): a trust region, so a refinement moves
# within the basin it starts in.
GN_MAX_STEP_M = 0.01
GN_MAX_STEP_RAD = 0.1
GAUSS_NEWTON_ITERS = 8
# Gauss-Newton stops early once no pose's squared residual fell by more than this fraction in a step
# (measured on 20-pose handle approaches: the loss settles to 1e-5 within 2-3 steps).
GN_REL_TOL = 1e-4
# Adam steps of a trajectory refinement (the paper's gradient-descent reference).
ADAM_REFINE_ITERS = 150


def gauss_newton_poses(field: DescriptorField, targets: torch.Tensor, init_poses: np.ndarray,
                       iters: int = GAUSS_NEWTON_ITERS, *, dof: str = "se3", axis=WORLD_UP, tilt_weight: float = 0.0,
                       max_turn: float | None = None, yaw_anchor: np.ndarray | None = None,
                       rel_tol: float = GN_REL_TOL) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt from each init pose (B, 4, 4) toward its target (B, D); returns poses, losses.

    The same objective, pose family and bounds as :func:`optimize_poses` (``dof``, ``axis``,
    ``tilt_weight``, ``max_turn``, ``yaw_anchor``), solved by second-order steps on the residual
    psi(T) - z instead of Adam on its norm: a refinement that starts near its minimum converges in a
    few steps where Adam needs a hundred. The Jacobian (D x 6, or D x 4 for ``xyz_yaw``) is taken by
    forward differences, every perturbed copy of every pose in one batched forward pass, so an
    iteration costs two forward passes and no backward pass. Steps are pose increments on the left
    (translation in metres, rotation in radians about the query origin, world axes), clipped to a
    trust region; each pose keeps its own damping, and a step that does not lower its cost is refused.
    The tilt prior enters as extra residuals weighted ``2 * tilt_weight * |psi - z|``, the distance taken at
    the init pose and then held, so that near the init the stationary points are about those of Adam's
    ``|psi - z| + tilt_weight * tilt^2``. Returned losses are the
    descriptor distances alone. ``iters >= 0`` is the most steps; it stops sooner once no pose's squared
    residual falls by more than ``rel_tol`` of itself in a step. 0 returns the init poses with their losses.
    """
    _check_dof(dof)
    T = torch.as_tensor(np.asarray(init_poses), dtype=torch.float32).clone()
    B = len(T)
    a = torch.as_tensor(_unit_axis(axis), dtype=torch.float32)
    restricted = dof == "xyz_yaw"
    n = 4 if restricted else 6
    up0 = T[:, :3, :3].transpose(1, 2) @ a
    penalise = not restricted and tilt_weight > 0
    if restricted and max_turn is not None:
        W = float(max_turn)
        phi0 = np.zeros(B) if yaw_anchor is None else yaw_offsets(np.asarray(init_poses), yaw_anchor, axis)
        lo = torch.as_tensor(-W - phi0, dtype=torch.float32)  # bounds of the yaw added to each init pose
        hi = torch.as_tensor(W - phi0, dtype=torch.float32)
    else:
        lo = hi = None
    turned = torch.zeros(B)

    def moved(T: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
        """Poses T (M, 4, 4) after left increments dx (M, n)."""
        w = dx[:, 3:4] * a if restricted else dx[:, 3:]
        out = T.clone()
        out[:, :3, :3] = axis_angle_to_matrix_torch(w) @ T[:, :3, :3]
        out[:, :3, 3] = T[:, :3, 3] + dx[:, :3]
        return out

    def residuals(T: torch.Tensor, copies: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (M, D [+ 3]) and descriptor distances (M,) of poses T (M = B * copies, 4, 4), pose b's
        copies in rows b * copies .. (b + 1) * copies - 1."""
        r = field(T) - targets.repeat_interleave(copies, 0)
        dist = r.norm(dim=-1)
        if tilt_w is not None:
            up = T[:, :3, :3].transpose(1, 2) @ a
            tilt = (up - up0.repeat_interleave(copies, 0)) * tilt_w.sqrt().repeat_interleave(copies)[:, None]
            r = torch.cat([r, tilt], dim=1)
        return r, dist

    steps = torch.tensor([GN_STEP_M] * 3 + [GN_STEP_RAD] * (n - 3))
    eye = torch.eye(n)
    dX = (eye * steps).repeat(B, 1)  # (B*n, n): pose b's copies b*n .. b*n + n - 1, the same every step
    lam = torch.full((B,), 1e-3)
    with torch.no_grad():
        tilt_w = None
        r, dist = residuals(T)
        if penalise:
            tilt_w = 2 * tilt_weight * dist.clamp_min(1e-6)
            r, dist = residuals(T)
        for _ in range(int(iters)):
            cost = r.pow(2).sum(-1)
            Tp = moved(T.repeat_interleave(n, 0), dX)
            rp, _ = residuals(Tp, n)
            J = ((rp.view(B, n, -1) - r[:, None]) / steps[None, :, None]).transpose(1, 2)  # (B, D, n)
            H = J.transpose(1, 2) @ J
            g = (J.transpose(1, 2) @ r[..., None])[..., 0]
            diag = torch.diagonal(H, dim1=1, dim2=2)
            A = H + (lam[:, None] * diag + 1e-9)[..., None] * eye
            dx = -torch.linalg.solve(A, g)
            # trust region on the translation and rotation parts
            st = dx[:, :3].norm(dim=1, keepdim=True)
            dx[:, :3] *= (GN_MAX_STEP_M / st.clamp_min(1e-12)).clamp(max=1.0)
            sr = dx[:, 3:].norm(dim=1, keepdim=True)
            dx[:, 3:] *= (GN_MAX_STEP_RAD / sr.clamp_min(1e-12)).clamp(max=1.0)
            if lo is not None:
                dx[:, 3] = (turned + dx[:, 3]).clamp(lo, hi) - turned
            Tn = moved(T, dx)
            rn, dn = residuals(Tn)
            new_cost = rn.pow(2).sum(-1)
            better = new_cost < cost
            settled = not bool(((cost - new_cost) > rel_tol * cost).any())
            T = torch.where(better[:, None, None], Tn, T)
            r = torch.where(better[:, None], rn, r)
            dist = torch.where(better, dn, dist)
            if restricted:
                turned = torch.where(better, turned + dx[:, 3], turned)
            lam = torch.where(better, (lam / 3).clamp_min(1e-7), (lam * 4).clamp_max(1e7))
            if settled:
                break
    return T.double().numpy(), dist.double().numpy()


def random_start_poses(cloud: np.ndarray, n: int, rng: np.random.Generator, spread: float | None = None) -> np.ndarray:
    """(n, 4, 4) uniform rotations, positions around the cloud (Gaussian, std = half its extent)."""
    cloud = np.asarray(cloud, dtype=float)
    centre = cloud.mean(0)
    if spread is None:
        spread = 0.5 * float(np.max(cloud.max(0) - cloud.min(0)))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = random_rotation(rng, n)
    T[:, :3, 3] = centre + rng.normal(scale=spread / 2, size=(n, 3))
    return T


def yaw_start_poses(cloud: np.ndarray, reference_pose: np.ndarray, n: int, rng: np.random.Generator,
                    axis=WORLD_UP, spread: float | None = None, yaw_window: float | None = None) -> np.ndarray:
    """(n, 4, 4) ``reference_pose`` turned about the world ``axis`` through the cloud's mean.

    Angles evenly spaced over the full turn with a random offset (``yaw_window`` radians: evenly over
    [-yaw_window, yaw_window] instead, for a reference that already has the right heading); positions
    jittered (Gaussian, std = half of ``spread``, default a tenth of the cloud's extent). The starts of
    ``dof="xyz_yaw"``.
    """
    cloud = np.asarray(cloud, dtype=float)
    centre = cloud.mean(0)
    if spread is None:
        spread = 0.1 * float(np.max(cloud.max(0) - cloud.min(0)))
    a = _unit_axis(axis)
    T_ref = np.asarray(reference_pose, dtype=float).reshape(4, 4)
    if yaw_window is None:
        thetas = 2 * np.pi * (rng.uniform() + np.arange(n)) / n
    else:
        thetas = np.linspace(-yaw_window, yaw_window, n) if n > 1 else np.zeros(1)
    T = np.tile(np.eye(4), (n, 1, 1))
    for i, th in enumerate(thetas):
        Rz = axis_angle_to_matrix(th * a)
        T[i, :3, :3] = Rz @ T_ref[:3, :3]
        T[i, :3, 3] = centre + Rz @ (T_ref[:3, 3] - centre)
    T[:, :3, 3] += rng.normal(scale=spread / 2, size=(n, 3))
    return T


# Largest turn (rad) of a trajectory refinement about the key pose it starts from, with a yaw window.
REFINE_MAX_TURN_RAD = float(np.radians(10.0))


def yaw_offsets(poses: np.ndarray, reference_pose: np.ndarray, axis=WORLD_UP) -> np.ndarray:
    """(S,) angles (rad, in (-pi, pi]) of the rotations R_i R_ref^T about the world ``axis``: how far each
    pose (S, 4, 4) has turned from the reference's heading (exact for the ``xyz_yaw`` family)."""
    a = _unit_axis(axis)
    # a unit vector perpendicular to the axis, and where each relative rotation takes it
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    R_rel = np.asarray(poses, dtype=float)[:, :3, :3] @ np.asarray(reference_pose, dtype=float)[:3, :3].T
    v = R_rel @ u
    return np.arctan2(np.cross(u, v) @ a, v @ u)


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
    sub = DescriptorField(model=field.model, encoded=field.encoded, query_points=field.query_points[idx])
    z = targets.reshape(targets.shape[0], Q, D)[:, idx].flatten(1) * (Q / len(idx)) ** 0.5
    return sub, z


def ndf_optimize(model: NDFModel, cloud: np.ndarray, target_z: np.ndarray, query_points: np.ndarray, *,
                 n_starts: int = 16, iters: int = 300, init_poses: np.ndarray | None = None,
                 rng: np.random.Generator | None = None, rotation: str = "axis_angle",
                 coarse_points: int = 64, keep: int = 4, fine_fraction: float = 0.4,
                 dof: str = "se3", reference_pose: np.ndarray | None = None, axis=WORLD_UP,
                 yaw_window: float | None = None, fine_refiner: str = "adam") -> OptimizeResult:
    """argmin_T ||target_z - psi(T | cloud)|| from ``n_starts`` random starts (or ``init_poses``) at once.

    cloud: (N, 3) metres, world frame. target_z: (Q*D,) descriptor (from :func:`descriptor`).
    query_points: (Q, 3) in the query frame. Returns every start's pose T_world_query and loss.

    Coarse to fine: all starts descend on a random subset of ``coarse_points`` query points
    (cheap: most starts only need to find their basin) for ``(1 - fine_fraction) * iters`` steps;
    the ``keep`` best then continue on every query point for the rest. Set ``coarse_points=0``
    for a single stage on all points. Losses are always the full descriptor distance. The fine stage is
    Adam (``fine_refiner="adam"``, default, ``fine_fraction * iters`` steps) or Gauss-Newton
    (``"gauss_newton"``, :data:`GAUSS_NEWTON_ITERS` steps, see :func:`gauss_newton_poses`). Measured on
    the 9 held-out mugs (seed 5, 16 starts, 300 steps), both give the same handle and rim transfers and
    upright mug-in-cabinet placements; Adam's longer fine stage is better on the frame-in-stand SE(3)
    search (median 14.7 mm / 14.9 deg against 17.5 mm / 19.0 deg), hence the default.

    ``dof="xyz_yaw"`` searches the restricted family T = [R_axis(theta) | t] @ ``reference_pose``
    (translation and a rotation about the fixed world ``axis``, default +z): an engineering prior for
    objects that rest upright on a known support, whose query pose keeps its tilt relative to gravity.
    Random starts are :func:`yaw_start_poses` of ``reference_pose`` (required unless ``init_poses``
    are given, whose rotations are then the bases). ``se3`` (default): the unrestricted search.
    """
    _check_dof(dof)
    field = DescriptorField.build(model, cloud, query_points)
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
    targets = _check_targets(target_z, field.dim, len(init_poses))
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
    _check_refiner(fine_refiner)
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


def adapt_trajectory(model: NDFModel, cloud: np.ndarray, target_zs: np.ndarray, query_points: np.ndarray, *,
                     demo_poses: np.ndarray | None = None, mode: str = "batched", key_index: int = -1,
                     n_starts: int = 16, iters: int = 300, refine_iters: int | None = None,
                     rng: np.random.Generator | None = None, rotation: str = "axis_angle",
                     dof: str = "se3", tilt_weight: float | None = None, axis=WORLD_UP,
                     yaw_window: float | None = None, refiner: str | None = None,
                     localize_refiner: str = "adam") -> TrajectoryResult:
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
    """
    import time

    if mode not in TRAJECTORY_MODES:
        raise UnknownNameError("trajectory mode", mode, TRAJECTORY_MODES)
    _check_dof(dof)
    refiner = refiner or ("gauss_newton" if mode == "batched" else "adam")
    _check_refiner(refiner)
    _check_refiner(localize_refiner)
    if refine_iters is None:
        refine_iters = GAUSS_NEWTON_ITERS if refiner == "gauss_newton" else ADAM_REFINE_ITERS
    rng = rng or np.random.default_rng(0)
    t_start = time.perf_counter()
    field = DescriptorField.build(model, cloud, query_points)
    Z = _check_targets(target_zs, field.dim, len(np.atleast_2d(np.asarray(target_zs))))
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

    def solve_from_random_starts(k: int) -> np.ndarray:
        if restricted:
            starts = yaw_start_poses(np.asarray(cloud), demo_poses[k], n_starts, rng, axis, yaw_window=yaw_window)
        else:
            starts = random_start_poses(np.asarray(cloud), n_starts, rng)
        res = solve_field(field, Z[k : k + 1].expand(n_starts, -1), starts, iters, rotation, dof=dof, axis=axis,
                          max_turn=yaw_window if restricted else None, yaw_anchor=demo_poses[k] if restricted else None,
                          fine_refiner=localize_refiner)
        if restricted:
            res = within_yaw_window(res, demo_poses[k], yaw_window, axis)
        return res.best_pose

    if mode == "batched":
        key = key_index % K
        T_key = solve_from_random_starts(key)
        t_localized = time.perf_counter()
        if demo_poses is None:
            init = np.tile(T_key, (K, 1, 1))
        else:
            init = compose(T_key @ invert_pose(demo_poses[key]), demo_poses)
        poses, losses = refined(init, Z)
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
