"""Gauss-Newton (Levenberg-Marquardt) refinement of poses toward target descriptors.

A refinement that starts near its minimum converges in a few second-order steps on the residual
psi(T) - z, where Adam on its norm needs a hundred; the Jacobian is taken by batched forward
differences, so an iteration costs two forward passes of the field and no backward pass.
"""

from __future__ import annotations

import numpy as np
import torch

from nodtamp.geometry_torch import axis_angle_to_matrix_torch
from nodtamp.ndf.descriptor import DescriptorField
from nodtamp.ndf.poses import WORLD_UP, check_dof, unit_axis, yaw_offsets

# Forward-difference steps of the Gauss-Newton Jacobian (metres, radians): small against the field's
# length scale (centimetres) and far above float32 round-off of the descriptor.
GN_STEP_M = 1e-3
GN_STEP_RAD = 1e-2
# Largest step of one Gauss-Newton update (metres, radians): a trust region, so a refinement moves
# within the basin it starts in.
GN_MAX_STEP_M = 0.01
GN_MAX_STEP_RAD = 0.1
GAUSS_NEWTON_ITERS = 8
# A pose's Gauss-Newton refinement stops once its squared residual fell by no more than this fraction in a
# step (measured on 20-pose handle approaches: the loss settles to 1e-5 within 2-3 steps).
GN_REL_TOL = 1e-4


def gauss_newton_poses(field: DescriptorField, targets: torch.Tensor, init_poses: np.ndarray,
                       iters: int = GAUSS_NEWTON_ITERS, *, dof: str = "se3", axis=WORLD_UP, tilt_weight: float = 0.0,
                       max_turn: float | None = None, yaw_anchor: np.ndarray | None = None,
                       rel_tol: float = GN_REL_TOL) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt from each init pose (B, 4, 4) toward its target (B, D); returns poses, losses.

    The same objective, pose family and bounds as :func:`nodtamp.ndf.optimize.optimize_poses` (``dof``, ``axis``,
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
    descriptor distances alone. ``iters >= 0`` is the most steps; each pose stops sooner, on its own, once its squared
    residual fell by no more than ``rel_tol`` of itself in a step (a refused step included), and leaves the
    batch: every pose comes out as it would refined alone (up to float32 round-off), and a batch costs
    what its slowest poses need. 0 returns the init poses with their losses.
    """
    check_dof(dof)
    T = torch.as_tensor(np.asarray(init_poses), dtype=torch.float32).clone()
    B = len(T)
    a = torch.as_tensor(unit_axis(axis), dtype=torch.float32)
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

    def residuals(T: torch.Tensor, idx: torch.Tensor, copies: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (M, D [+ 3]) and descriptor distances (M,) of poses T (M = len(idx) * copies, 4, 4) of
        the poses ``idx``, pose idx[j]'s copies in rows j * copies .. (j + 1) * copies - 1."""
        m = len(idx)
        # Pose b's copies against its own target by broadcasting: the same numbers as repeating the targets,
        # without a (m * copies, D) copy of them.
        r = (field(T).view(m, copies, -1) - targets[idx][:, None]).view(m * copies, -1)
        dist = r.norm(dim=-1)
        if tilt_w is not None:
            up = T[:, :3, :3].transpose(1, 2) @ a
            tilt = (up - up0[idx].repeat_interleave(copies, 0)) * tilt_w[idx].sqrt().repeat_interleave(copies)[:, None]
            r = torch.cat([r, tilt], dim=1)
        return r, dist

    steps = torch.tensor([GN_STEP_M] * 3 + [GN_STEP_RAD] * (n - 3))
    eye = torch.eye(n)
    lam = torch.full((B,), 1e-3)
    every = torch.arange(B)
    with torch.no_grad():
        tilt_w = None
        r, dist = residuals(T, every)
        if penalise:
            tilt_w = 2 * tilt_weight * dist.clamp_min(1e-6)
            r, dist = residuals(T, every)
        active = every  # the poses still improving; each stops on its own, as it would alone
        for _ in range(int(iters)):
            if len(active) == 0:
                break
            m = len(active)
            Ta, ra = T[active], r[active]
            cost = ra.pow(2).sum(-1)
            Tp = moved(Ta.repeat_interleave(n, 0), (eye * steps).repeat(m, 1))
            rp, _ = residuals(Tp, active, n)
            J = ((rp.view(m, n, -1) - ra[:, None]) / steps[None, :, None]).transpose(1, 2)  # (m, D, n)
            H = J.transpose(1, 2) @ J
            g = (J.transpose(1, 2) @ ra[..., None])[..., 0]
            diag = torch.diagonal(H, dim1=1, dim2=2)
            A = H + (lam[active][:, None] * diag + 1e-9)[..., None] * eye
            dx = -torch.linalg.solve(A, g)
            # trust region on the translation and rotation parts
            st = dx[:, :3].norm(dim=1, keepdim=True)
            dx[:, :3] *= (GN_MAX_STEP_M / st.clamp_min(1e-12)).clamp(max=1.0)
            sr = dx[:, 3:].norm(dim=1, keepdim=True)
            dx[:, 3:] *= (GN_MAX_STEP_RAD / sr.clamp_min(1e-12)).clamp(max=1.0)
            if lo is not None:
                dx[:, 3] = (turned[active] + dx[:, 3]).clamp(lo[active], hi[active]) - turned[active]
            Tn = moved(Ta, dx)
            rn, dn = residuals(Tn, active)
            new_cost = rn.pow(2).sum(-1)
            better = new_cost < cost
            going = (cost - new_cost) > rel_tol * cost
            T[active] = torch.where(better[:, None, None], Tn, Ta)
            r[active] = torch.where(better[:, None], rn, ra)
            dist[active] = torch.where(better, dn, dist[active])
            if restricted:
                turned[active] = torch.where(better, turned[active] + dx[:, 3], turned[active])
            lam[active] = torch.where(better, (lam[active] / 3).clamp_min(1e-7), (lam[active] * 4).clamp_max(1e7))
            active = active[going]
    return T.double().numpy(), dist.double().numpy()
