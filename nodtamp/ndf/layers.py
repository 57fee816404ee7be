"""Vector-neuron layers (Deng et al., 2021): SO(3)-equivariant building blocks.

A vector-neuron feature here is a tensor ``(..., C, 3)``: C channels, each a 3-vector, with any
leading dims (batch, points, neighbours). The vector axis is last so norms and dot products reduce
a contiguous axis (a strided reduction over a middle axis was ~20x slower on CPU). Every layer
commutes with a rotation applied to the vector axis, so an encoder built from them maps a rotated
cloud to a rotated latent.
"""

from __future__ import annotations

import torch
from torch import nn

_EPS = 1e-6


class VNLinear(nn.Module):
    """Channel mixing ``(..., Cin, 3) -> (..., Cout, 3)``; no bias (a bias would break equivariance)."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(c_out, c_in))
        nn.init.kaiming_uniform_(self.weight, a=5**0.5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # One matrix product over all leading dims and the vector axis ((..., 3, Cin) @ (Cin, Cout)), not
        # ``weight @ x``, which broadcasts into one tiny (Cout, Cin) @ (Cin, 3) product per point and
        # neighbour: the same numbers to float32 rounding, about twice as fast in the encoder on the CPU.
        return nn.functional.linear(x.transpose(-1, -2), self.weight).transpose(-1, -2)


class VNBatchNorm(nn.Module):
    """Batch norm of the vector norms, rescaling each vector (direction kept, so still equivariant)."""

    def __init__(self, channels: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        norm = torch.sqrt((x * x).sum(-1) + _EPS)  # (..., C)
        shape = norm.shape
        norm_bn = self.bn(norm.reshape(-1, shape[-1])).reshape(shape)
        return x * (norm_bn / norm).unsqueeze(-1)


class VNLeakyReLU(nn.Module):
    """Leaky ReLU on vectors: the part of x pointing against a learned direction d(x) is projected out."""

    def __init__(self, channels: int, negative_slope: float = 0.2):
        super().__init__()
        self.map_to_dir = VNLinear(channels, channels)
        self.negative_slope = negative_slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = self.map_to_dir(x)
        dot = (x * d).sum(-1, keepdim=True)
        d_norm_sq = (d * d).sum(-1, keepdim=True)
        # x - min(dot, 0)/|d|^2 d: unchanged where dot >= 0, projected onto d's orthogonal plane otherwise.
        out = x - (torch.clamp(dot, max=0.0) / (d_norm_sq + _EPS)) * d
        return self.negative_slope * x + (1 - self.negative_slope) * out


class VNLinearLeakyReLU(nn.Module):
    """VNLinear -> VNBatchNorm -> VNLeakyReLU."""

    def __init__(self, c_in: int, c_out: int, negative_slope: float = 0.2, batch_norm: bool = True):
        super().__init__()
        self.linear = VNLinear(c_in, c_out)
        self.bn = VNBatchNorm(c_out) if batch_norm else nn.Identity()
        self.act = VNLeakyReLU(c_out, negative_slope)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.linear(x)))


def knn_indices(points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, N, k) of each point's k nearest neighbours (itself included) in points (B, N, 3)."""
    return torch.cdist(points, points).topk(k, dim=-1, largest=False).indices


def edge_features(points: torch.Tensor, k: int) -> torch.Tensor:
    """DGCNN-style local features ``(B, N, k, 2, 3)``: (neighbour - centre, centre) per edge.

    Both channels are vectors that rotate with the cloud, so the edge feature is equivariant.
    """
    B, N, _ = points.shape
    idx = knn_indices(points, k)
    neighbours = points[torch.arange(B, device=points.device)[:, None, None], idx]  # (B, N, k, 3)
    centre = points.unsqueeze(2).expand(B, N, k, 3)
    return torch.stack([neighbours - centre, centre], dim=-2)
