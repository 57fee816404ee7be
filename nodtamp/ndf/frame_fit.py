"""Settling the latent frame on an observed cloud by the field's own reconstruction (``frame_fit="spin"``).

A global field reads each query in a frame F made from two learned latent directions (Gram-Schmidt,
:meth:`~nodtamp.ndf.model.InvariantDecoder.canonical_frame`). On the tabletop's partial views of a mug the
first axis is steady, but the frame's turn about it is not: the second direction is a weak combination of
the latent, and a view that hides part of the handle turns it by tens of degrees (34-142 deg from the
demo's frame on 4 of the 9 perceived MugPicking test mugs). Every descriptor then reads the query in a
turned frame and differs from the demo's as much as another object's would.

The fit keeps the latent and chooses the turn R about F's first axis for which the decoder, reading the
cloud in F R, reconstructs that cloud best: the mean absolute predicted signed distance at the cloud's own
points, over a grid of :data:`SPIN_STEP_DEG` and refined by a parabola through the best grid angle and its
neighbours. The cost is a function of the cloud alone and invariant to moving it, so the settled frame
still rotates with the cloud (the field stays SE(3)-equivariant). A shape the field reconstructs nearly as
well upside down keeps that ambiguity (the half-turn about the first axis).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from nodtamp.ndf.encoding import EncodedCloud

# (encoded cloud, query points (B, Q, 3) metres, world frame) -> predicted signed distance (B, Q) metres:
# ``NDFModel.signed_distance``.
SignedDistance = Callable[[EncodedCloud, torch.Tensor], torch.Tensor]

__all__ = ["FIT_POINTS", "SPIN_STEP_DEG", "SignedDistance", "fit_spin", "spin_costs", "turn_about_first_axis"]

SPIN_STEP_DEG = 10.0
# At most this many of the cloud's points score each turn.
FIT_POINTS = 512


def turn_about_first_axis(angles_rad: torch.Tensor) -> torch.Tensor:
    """(A, 3, 3) rotations about the frame's first axis by ``angles_rad`` (A,)."""
    c, s = torch.cos(angles_rad), torch.sin(angles_rad)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    return torch.stack([torch.stack([one, zero, zero], -1), torch.stack([zero, c, -s], -1),
                        torch.stack([zero, s, c], -1)], -2)


def spin_costs(signed_distance: SignedDistance, enc: EncodedCloud, cloud: torch.Tensor,
               angles_rad: torch.Tensor) -> torch.Tensor:
    """(B, A) mean |signed distance| (metres) the field predicts at the points of ``cloud`` (B, N, 3),
    metres, world frame, with the latent frame of ``enc`` turned by each of ``angles_rad`` (A,). All A
    turns go through the decoder as one batch of A * B clouds."""
    B, A = enc.latent.shape[0], len(angles_rad)
    R = turn_about_first_axis(angles_rad.to(enc.latent.dtype))  # (A, 3, 3)

    def tiled(x: torch.Tensor | None) -> torch.Tensor | None:  # (B, ...) -> (A * B, ...), turn-major
        return None if x is None else x.repeat(A, *([1] * (x.ndim - 1)))

    batch = replace(enc, latent=tiled(enc.latent), centre=tiled(enc.centre), frame=tiled(enc.frame),
                    points=tiled(enc.points), point_feats=tiled(enc.point_feats),
                    turn=R.repeat_interleave(B, dim=0))
    with torch.no_grad():
        sd = signed_distance(batch, tiled(cloud.to(enc.latent.dtype)))  # (A * B, N)
    return sd.abs().mean(-1).reshape(A, B).T


def fit_spin(signed_distance: SignedDistance, enc: EncodedCloud, cloud: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) the turn about the latent frame's first axis that best reconstructs ``cloud`` ((N, 3) or
    (B, N, 3), metres, world frame: the cloud ``enc`` encodes)."""
    pts = cloud if cloud.ndim == 3 else cloud.unsqueeze(0)
    # Every k-th point, at most FIT_POINTS of them: chosen by the cloud's own order, so the same points
    # however the cloud is moved, and the cost stays a function of the cloud alone.
    pts = pts[:, :: max(1, -(-pts.shape[1] // FIT_POINTS))]
    step = np.radians(SPIN_STEP_DEG)
    grid = torch.arange(0.0, 2 * np.pi - 1e-9, step, dtype=torch.float64)
    cost = spin_costs(signed_distance, enc, pts, grid).double()  # (B, A)
    k = cost.argmin(-1)
    A = len(grid)
    c0 = cost.gather(1, k[:, None])[:, 0]
    cm = cost.gather(1, ((k - 1) % A)[:, None])[:, 0]
    cp = cost.gather(1, ((k + 1) % A)[:, None])[:, 0]
    curv = cm - 2 * c0 + cp
    # The vertex of the parabola through the three; a flat or concave triple keeps the grid angle.
    shift = torch.where(curv > 1e-12, 0.5 * (cm - cp) / curv.clamp_min(1e-12), torch.zeros_like(curv))
    angle = grid[k] + shift.clamp(-0.5, 0.5) * step
    return turn_about_first_axis(angle).to(enc.latent.dtype)
