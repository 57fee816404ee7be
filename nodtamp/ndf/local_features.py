"""Local equivariant features of a cloud, interpolated at query points (the "local" NDF design).

After EquivGIF (Chen et al., ECCV 2022) and Local NDF (Chun et al., ICRA 2023): besides the one global
latent, every cloud point keeps its own equivariant feature (C_l, 3) from the encoder, and a query point x
reads the features of its k nearest cloud points. The decoder sees them as invariants: their coordinates
in the decoder's equivariant frame F (rotating with the cloud), plus the offset of x from its local
surface patch, ``d = x - sum_j w_j p_j``, in the same frame.

Weights. ``w_j ∝ max(0, 1 / (r_j + eps) - 1 / (r_{k+1} + eps))`` over the k nearest points at distances
r_1 <= ... <= r_k, with r_{k+1} the next one's: a point's weight falls to zero just as it leaves the k
nearest, so the interpolation (and with it the descriptor) is continuous in x, which the pose optimiser's
gradients need. Plain inverse-distance weights jump where the neighbour set changes.

Shapes: query (B, Q, 3), points (Bc, N, 3) with Bc = 1 (one cloud, any batch of queries) or B; all in the
model's network units (cloud-centred metres times ``coord_scale``).
"""

from __future__ import annotations

import torch

__all__ = ["gather_points", "interpolation_weights"]

_EPS = 1e-3  # network units (0.1 mm at coord_scale 10): keeps 1 / r finite on a cloud point


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (Bc, N, ...) at indices idx (B, Q, k) -> (B, Q, k, ...); Bc is 1 or B."""
    if values.shape[0] == 1:
        return values[0][idx]
    b = torch.arange(idx.shape[0], device=idx.device)[:, None, None]
    return values[b, idx]


def interpolation_weights(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(idx (B, Q, k) of the k nearest points, weights (B, Q, k) summing to 1), differentiable in query.

    The neighbour search runs without gradient; the distances that set the weights are recomputed from the
    gathered points, so d(weights)/d(query) is exact wherever the neighbour set is fixed, and the weights
    are continuous where it changes (see the module docstring).
    """
    n = points.shape[1]
    k = max(1, min(k, n - 1))
    with torch.no_grad():
        pts = points.expand(query.shape[0], -1, -1) if points.shape[0] == 1 else points
        d2 = torch.cdist(query.detach(), pts).square_()
        idx = d2.topk(k + 1, dim=-1, largest=False).indices  # (B, Q, k + 1), nearest first
    near = gather_points(points, idx)  # (B, Q, k + 1, 3)
    r = torch.sqrt(((query[:, :, None, :] - near) ** 2).sum(-1) + _EPS**2)  # (B, Q, k + 1)
    inv = 1.0 / r
    w = (inv[..., :k] - inv[..., k:]).clamp_min(0.0)
    total = w.sum(-1, keepdim=True)
    # All k + 1 at one distance (a query equidistant from them): equal weights.
    w = torch.where(total > 1e-9, w / total.clamp_min(1e-9), torch.full_like(w, 1.0 / k))
    return idx[..., :k], w
