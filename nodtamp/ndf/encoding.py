"""Records of an encoded cloud: its latent (and per-point features), and the decoder's first layer with every
cloud-only term folded in, reused for many descriptor queries (see :mod:`nodtamp.ndf.model`)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["DecoderContext", "EncodedCloud", "LocalContext", "linear_per_cloud"]


@dataclass(frozen=True)
class LocalContext:
    """The local design's cloud-only terms: points (Bc, N, 3) centred, network units; point_h (Bc, N, H)
    each point's features through the first layer; offset_w (Bc, H, 3) the layer's weight on the offset
    from the local patch (frame folded in for the latent frame); norm_w (H,) its weight on |offset|^2. With
    frame-free local invariants nothing folds: point_feats (Bc, N, C_l, 3), and the other three are None."""

    points: torch.Tensor
    point_h: torch.Tensor | None
    offset_w: torch.Tensor | None
    norm_w: torch.Tensor | None
    point_feats: torch.Tensor | None = None


@dataclass(frozen=True)
class DecoderContext:
    """The decoder's first layer with every term that depends only on the cloud folded in (inference).

    The first layer is linear in the latent-dependent inputs ``<x, z_c>`` and ``<z_c, W z>``, so for a
    fixed cloud they fold into a (H, 4) weight on (x, |x|^2) and a bias: per query point the layer costs
    a (H + 4) x H product instead of (H + 1 + 2C) x H, and nothing is repeated per pose of a batch. The
    same numbers as :meth:`InvariantDecoder.forward` up to float32 round-off.

    Weights are in ``nn.Linear`` layout (out, in), one per encoded cloud (Bc of them; 1 for one cloud,
    shared by any pose batch as one matrix product over all its points). centre: (Bc, 3) cloud mean,
    metres; embed_w: (Bc, H, 3) the Fourier embedding's weight with the latent frame folded in (F^T x),
    or for the principal frame (``frame`` not None) the plain weight, applied to |F^T x|; frame: (Bc, 3,
    3) or None; in_w: (Bc, H, H + 4) the first layer's weight on (embedding, x, |x|^2); in_b: (Bc, H).
    """

    centre: torch.Tensor
    embed_w: torch.Tensor
    frame: torch.Tensor | None
    in_w: torch.Tensor
    in_b: torch.Tensor
    local: LocalContext | None = None


def linear_per_cloud(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor | None) -> torch.Tensor:
    """x (B, Q, in) by per-cloud weights w (Bc, out, in), bias b (Bc, out) or None; Bc is 1 or B."""
    if w.shape[0] == 1:
        return torch.nn.functional.linear(x, w[0], None if b is None else b[0])
    y = x @ w.transpose(1, 2)
    return y if b is None else y + b[:, None]


@dataclass(frozen=True)
class EncodedCloud:
    """A cloud encoded once, reused for many descriptor queries.

    latent: (B, C, 3) equivariant latent; centre: (B, 3) cloud mean in metres (world frame);
    frame: (B, 3, 3) the cloud's principal frame for models with ``frame="pca"``, else None;
    points (B, N, 3) the centred cloud in network units and point_feats (B, N, C_l, 3) its per-point
    equivariant features, for the local design (else None); turn: (B, 3, 3) the latent frame's turn in its
    own coordinates, settled on this cloud (``NDFConfig.frame_fit``), else None.
    """

    latent: torch.Tensor
    centre: torch.Tensor
    frame: torch.Tensor | None = None
    points: torch.Tensor | None = None
    point_feats: torch.Tensor | None = None
    turn: torch.Tensor | None = None
