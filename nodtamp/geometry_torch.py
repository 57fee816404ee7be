"""Batched torch SE(3) helpers, the differentiable counterparts of :mod:`nodtamp.geometry`.

Same conventions as :mod:`nodtamp.geometry` (``T_a_b`` maps frame-``b`` coordinates to frame ``a``; metres,
radians). Every function takes device and dtype from its inputs, accepts leading batch dimensions and is
differentiable (used by gradient descent in ``nodtamp.ndf``). Kept apart from the numpy toolkit so that
numpy-only callers never load torch.
"""

from __future__ import annotations

import torch

from nodtamp.errors import UnknownNameError


def skew_torch(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    return torch.stack(
        [
            torch.stack([z, -v[..., 2], v[..., 1]], -1),
            torch.stack([v[..., 2], z, -v[..., 0]], -1),
            torch.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def axis_angle_to_matrix_torch(rotvec: torch.Tensor) -> torch.Tensor:
    """Differentiable Rodrigues (..., 3) -> (..., 3, 3); Taylor series near 0 keeps gradients finite."""
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)[..., None]
    small = theta2 < 1e-8
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2_safe)
    A = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    B = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2_safe)
    K = skew_torch(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(K.shape)
    return eye + A * K + B * (K @ K)


def rot6d_to_matrix_torch(x6: torch.Tensor) -> torch.Tensor:
    """Zhou et al.'s continuous 6D rotation: (..., 6) = first two columns -> (..., 3, 3) by Gram-Schmidt."""
    a1, a2 = x6[..., :3], x6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    a2p = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2p / a2p.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d_torch(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, the inverse of :func:`rot6d_to_matrix_torch`."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def make_pose_torch(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3), (..., 3) -> (..., 4, 4)."""
    bottom = torch.zeros(R.shape[:-2] + (1, 4), dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1
    return torch.cat([torch.cat([R, t[..., None]], -1), bottom], -2)


def transform_points_torch(T_a_b: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) applied to (..., N, 3) -> (..., N, 3)."""
    return points_b @ T_a_b[..., :3, :3].transpose(-1, -2) + T_a_b[..., None, :3, 3]


def invert_pose_torch(T_a_b: torch.Tensor) -> torch.Tensor:
    """Rigid inverse (..., 4, 4)."""
    Rt = T_a_b[..., :3, :3].transpose(-1, -2)
    return make_pose_torch(Rt, -(Rt @ T_a_b[..., :3, 3:])[..., 0])


def pose_from_params_torch(translation: torch.Tensor, rotation: torch.Tensor, parametrisation: str) -> torch.Tensor:
    """Pose (..., 4, 4) from free optimisation parameters.

    parametrisation: ``"axis_angle"`` (rotation (..., 3)) or ``"6d"`` (rotation (..., 6)).
    """
    if parametrisation == "axis_angle":
        R = axis_angle_to_matrix_torch(rotation)
    elif parametrisation == "6d":
        R = rot6d_to_matrix_torch(rotation)
    else:
        raise UnknownNameError("rotation parametrisation", parametrisation, ["axis_angle", "6d"])
    return make_pose_torch(R, translation)
