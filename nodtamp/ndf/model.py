"""Neural descriptor field: VN-PointNet encoder (k-NN local features) + occupancy decoder.

After NDF (Simeonov et al., 2021). The encoder maps a centred point cloud to an SO(3)-equivariant
latent ``(C, 3)``; the decoder sees only rotation-invariant products of latent and query point,
so occupancy and the descriptor (its concatenated hidden activations) are SE(3)-invariant once the
cloud is centred on its mean (translation) and the latent rotates with the cloud (rotation).

Units: callers pass metres in the world frame; the model multiplies by ``config.coord_scale``
internally so its inputs are of order one.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import nn

from nodtamp.errors import InvalidInputError
from nodtamp.ndf.config import NDFConfig
from nodtamp.ndf.encoding import DecoderContext, EncodedCloud, LocalContext, linear_per_cloud
from nodtamp.ndf.frame_fit import fit_spin
from nodtamp.ndf.layers import VNLinear, VNLinearLeakyReLU, edge_features
from nodtamp.ndf.local_features import gather_points, interpolation_weights


def principal_frame(points: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotations (columns: axes of decreasing spread) of centred clouds ``points`` (B, N, 3).

    Each axis is signed so the cloud's third moment along it is >= 0; the third column is the cross
    product of the first two (a proper rotation). Equivariant: rotating the cloud rotates the frame.
    No gradient flows through it (the cloud is an observation, never optimised).
    """
    with torch.no_grad():
        p = points.double()
        cov = p.transpose(1, 2) @ p / p.shape[1]
        axes = torch.linalg.eigh(cov).eigenvectors.flip(-1)  # descending spread
        skew = ((p @ axes) ** 3).mean(1)  # (B, 3)
        axes = axes * torch.where(skew >= 0, 1.0, -1.0).to(axes.dtype)[:, None, :]
        third = torch.cross(axes[..., 0], axes[..., 1], dim=-1)
        return torch.stack([axes[..., 0], axes[..., 1], third], -1).to(points.dtype)


class VNPointNetEncoder(nn.Module):
    """Point cloud (B, N, 3), centred -> equivariant latent (B, C, 3) and, for the local design, per-point
    equivariant features (B, N, C_l, 3) (else None)."""

    def __init__(self, cfg: NDFConfig):
        super().__init__()
        c = cfg.encoder_channels
        self.k = cfg.k
        # The edge layer runs on (N * k) vectors per cloud, by far the largest tensor: keep it narrow.
        self.edge = VNLinearLeakyReLU(2, cfg.edge_channels)
        self.lift = VNLinear(cfg.edge_channels, c)
        # Residual PointNet blocks: each point's features concatenated with the cloud's mean feature.
        self.blocks = nn.ModuleList([VNLinearLeakyReLU(2 * c, c) for _ in range(cfg.encoder_layers)])
        self.out = VNLinear(2 * c, cfg.latent_channels)
        self.local = VNLinear(c, cfg.local_channels) if cfg.local_channels > 0 else None

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        k = min(self.k, points.shape[1])
        x = self.lift(self.edge(edge_features(points, k)).mean(2))  # (B, N, c, 3)
        for block in self.blocks:
            pooled = x.mean(1, keepdim=True).expand_as(x)
            x = x + block(torch.cat([x, pooled], -2))
        # Mean pooling plus a norm-weighted pooling: the weights depend only on vector norms
        # (rotation invariant), so the weighted sum stays equivariant.
        weights = torch.sqrt((x * x).sum(-1, keepdim=True) + 1e-6).softmax(1)
        latent = self.out(torch.cat([x.mean(1), (weights * x).sum(1)], -2))  # (B, C, 3)
        return latent, (None if self.local is None else self.local(x))


class ResnetBlockFC(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.fc0 = nn.Linear(width, width)
        self.fc1 = nn.Linear(width, width)
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc1(torch.relu(self.fc0(torch.relu(x))))


class InvariantDecoder(nn.Module):
    """Query points (B, Q, 3) + latent (B, C, 3) -> heads (B, Q, 2) and activations (B, Q, n_blocks*H).

    The head is the signed distance s (network units, negative inside); the occupancy logit is
    -s / tau. One head serves both losses: the truncated-distance L1 is smooth and informative far
    from the surface (a thin wall's occupancy alone is a near-zero-measure target whose best smooth
    fit is "all empty"), the BCE on -s/tau sharpens the zero level set where IoU is decided.

    Inputs per query point x: the query in a latent-derived equivariant frame (F^T x), |x|^2,
    <x, z_c> for every latent channel c, and <z_c, W z> (latent invariants), all unchanged when x
    and z rotate together.
    """

    def __init__(self, cfg: NDFConfig):
        super().__init__()
        C, H = cfg.latent_channels, cfg.hidden
        self.z_dir = VNLinear(C, C)
        # An equivariant frame F (3x3) from two learned combinations of the latent vectors
        # (Gram-Schmidt). The query in that frame, F^T x, is invariant and keeps all three of its
        # coordinates; the projections <x, z_c> alone see x only along the latent's span, which is
        # nearly degenerate at initialisation, and training stalled at the "all empty" prior.
        self.frame_dirs = VNLinear(C, 2)
        # Sinusoidal embedding of the canonical coordinates (Fourier features): a ReLU MLP on raw
        # coordinates is biased toward smooth fields and sat at the prior on thin mug walls for
        # thousands of steps; a sine first layer fit the same shape to 98% in 300 steps.
        self.embed = nn.Linear(3, H)
        nn.init.normal_(self.embed.weight, std=cfg.fourier_scale)
        nn.init.uniform_(self.embed.bias, -3.14159, 3.14159)
        self.fc_in = nn.Linear(H + 1 + 2 * C, H)
        self.blocks = nn.ModuleList([ResnetBlockFC(H) for _ in range(cfg.n_blocks)])
        self.fc_out = nn.Linear(H, 1)
        # Local design: the interpolated per-point features in the decoder frame (3 C_l), the offset from
        # the local patch in that frame (3) and its squared length (1), added to the first layer.
        self.local_k = cfg.local_k
        self.local_free = cfg.local_invariants == "free"
        n_local = 3 * cfg.local_channels + (1 if self.local_free else 4)
        self.fc_local = nn.Linear(n_local, H, bias=False) if cfg.local_channels > 0 else None

    def _point_invariants(self, point_feats: torch.Tensor, F: torch.Tensor, signless: bool) -> torch.Tensor:
        """(B, N, 3 C_l) coordinates of per-point features (B, N, C_l, 3) in frames F (B, 3, 3)."""
        g = point_feats @ F[:, None]
        return (g.abs() if signless else g).flatten(2)

    def _local_offset(self, query: torch.Tensor, points: torch.Tensor, idx: torch.Tensor,
                      w: torch.Tensor) -> torch.Tensor:
        """(B, Q, 3) offset of each query from the weighted mean of its neighbours."""
        return query - (w[..., None] * gather_points(points, idx)).sum(2)

    def local_term(self, query: torch.Tensor, F: torch.Tensor, signless: bool, points: torch.Tensor,
                   point_feats: torch.Tensor) -> torch.Tensor:
        """Reference path of the local design's first-layer term (B, Q, H)."""
        idx, w = interpolation_weights(query, points, self.local_k)
        if self.local_free:
            f = (w[..., None, None] * gather_points(point_feats, idx)).sum(2)  # (B, Q, C_l, 3)
            d = self._local_offset(query, points, idx, w)
            inv = [(f * d[:, :, None]).sum(-1), (f * f).sum(-1), (f * f.roll(1, dims=2)).sum(-1)]
            return self.fc_local(torch.cat([*inv, (d * d).sum(-1, keepdim=True)], -1))
        g = (w[..., None] * gather_points(self._point_invariants(point_feats, F, signless), idx)).sum(2)
        d = self._local_offset(query, points, idx, w)
        dF = d @ F
        dF = dF.abs() if signless else dF
        return self.fc_local(torch.cat([g, dF, (d * d).sum(-1, keepdim=True)], -1))

    def canonical_frame(self, latent: torch.Tensor, turn: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, 3) rotation whose columns rotate with the latent (B, C, 3), times ``turn`` (B, 3, 3), a
        rotation in that frame's own coordinates (:mod:`nodtamp.ndf.frame_fit`), where given."""
        u = self.frame_dirs(latent)  # (B, 2, 3)
        b1 = u[:, 0] / u[:, 0].norm(dim=-1, keepdim=True).clamp_min(1e-6)
        u2 = u[:, 1] - (b1 * u[:, 1]).sum(-1, keepdim=True) * b1
        b2 = u2 / u2.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        F = torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)
        return F if turn is None else F @ turn.to(F.dtype)

    def context(self, latent: torch.Tensor, frame: torch.Tensor | None, centre: torch.Tensor,
                points: torch.Tensor | None = None, point_feats: torch.Tensor | None = None,
                turn: torch.Tensor | None = None) -> DecoderContext:
        """The cloud-only terms of the first layer for latent (B, C, 3) (see :class:`DecoderContext`)."""
        H, C, B = self.embed.out_features, latent.shape[1], latent.shape[0]
        w = self.fc_in.weight  # (H, H + 1 + 2C): [embedding | |x|^2 | <x, z_c> | <z_c, W z>]
        w_emb, w_norm, w_z, w_inv = w[:, :H], w[:, H : H + 1], w[:, H + 1 : H + 1 + C], w[:, H + 1 + C :]
        z_inv = (latent * self.z_dir(latent)).sum(-1)  # (B, C)
        # sum_c w_z[:, c] <x, z_c> = (w_z @ latent) x: a (H, 3) weight per cloud.
        in_w = torch.cat([w_emb.expand(B, H, H), w_z @ latent, w_norm.expand(B, H, 1)], 2).contiguous()
        in_b = z_inv @ w_inv.T + self.fc_in.bias
        # embed(F^T x) = (E F^T) x + e: F's columns fold into the embedding's weight (latent frame only; the
        # principal frame's coordinates are taken unsigned first, which does not fold).
        F = self.canonical_frame(latent, turn) if frame is None else frame
        if frame is None:
            embed_w = (self.embed.weight @ F.transpose(1, 2)).contiguous()
        else:
            embed_w = self.embed.weight.expand(B, H, 3).contiguous()
        local = None
        if self.fc_local is not None and self.local_free:  # nothing folds: the reference path at each query
            local = LocalContext(points=points, point_h=None, offset_w=None, norm_w=None, point_feats=point_feats)
        elif self.fc_local is not None:
            n_g = self.fc_local.in_features - 4
            w_loc = self.fc_local.weight
            w_g, w_d, w_n = w_loc[:, :n_g], w_loc[:, n_g : n_g + 3], w_loc[:, -1]
            point_h = self._point_invariants(point_feats, F, frame is not None) @ w_g.T  # (B, N, H)
            # (W_d F^T) d for the latent frame; the principal frame's |F^T d| does not fold.
            off_w = (w_d @ F.transpose(1, 2)).contiguous() if frame is None else w_d.expand(B, H, 3).contiguous()
            local = LocalContext(points=points, point_h=point_h, offset_w=off_w, norm_w=w_n)
        return DecoderContext(centre=centre, embed_w=embed_w, frame=frame, in_w=in_w, in_b=in_b, local=local)

    def activations(self, query: torch.Tensor, ctx: DecoderContext) -> torch.Tensor:
        """Hidden activations (B, Q, n_blocks*H) at query points (B, Q, 3), network units, cloud-centred:
        what :meth:`forward` returns second, computed from a :class:`DecoderContext`."""
        x = query if ctx.frame is None else (query @ ctx.frame).abs()
        emb = torch.sin(linear_per_cloud(x, ctx.embed_w, self.embed.bias[None]))
        h = linear_per_cloud(torch.cat([emb, query, (query * query).sum(-1, keepdim=True)], -1), ctx.in_w, ctx.in_b)
        if ctx.local is not None and self.local_free:
            h = h + self.local_term(query, None, False, ctx.local.points, ctx.local.point_feats)
        elif ctx.local is not None:
            loc = ctx.local
            idx, w = interpolation_weights(query, loc.points, self.local_k)
            d = self._local_offset(query, loc.points, idx, w)
            dF = d if ctx.frame is None else (d @ ctx.frame).abs()
            h = h + (w[..., None] * gather_points(loc.point_h, idx)).sum(2) + linear_per_cloud(dF, loc.offset_w, None)
            h = h + (d * d).sum(-1, keepdim=True) * loc.norm_w
        acts = []
        for block in self.blocks:
            h = block(h)
            acts.append(h)
        return torch.cat(acts, -1)

    def forward(self, query: torch.Tensor, latent: torch.Tensor, frame: torch.Tensor | None = None,
                points: torch.Tensor | None = None,
                point_feats: torch.Tensor | None = None,
                turn: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """frame: (B, 3, 3) the cloud's own frame (config ``frame="pca"``); None: from the latent (turned by
        ``turn`` (B, 3, 3) where given).
        points (B, N, 3) / point_feats (B, N, C_l, 3): the centred cloud and its per-point features (local
        design only)."""
        Q = query.shape[-2]
        net_p = (query * query).sum(-1, keepdim=True)
        net_z = torch.einsum("bqi,bci->bqc", query, latent)
        z_inv = (latent * self.z_dir(latent)).sum(-1)  # (B, C)
        F = self.canonical_frame(latent, turn) if frame is None else frame
        if frame is None:
            x_canonical = query @ F  # (B, Q, 3) = (F^T x)^T
        else:
            # Unsigned coordinates along the principal axes: an axis's sign is set by the cloud's
            # third moment, which a symmetric shape leaves at zero, so the sign is noise there (a
            # cabinet's frame turned over about its opening axis between instances, and the demo's
            # descriptors then matched the upside-down placement). Which side is which still reaches
            # the decoder through <x, z_c>.
            x_canonical = (query @ frame).abs()
        emb = torch.sin(self.embed(x_canonical))
        h = self.fc_in(torch.cat([emb, net_p, net_z, z_inv.unsqueeze(1).expand(-1, Q, -1)], -1))
        if self.fc_local is not None:
            h = h + self.local_term(query, F, frame is not None, points, point_feats)
        acts = []
        for block in self.blocks:
            h = block(h)
            acts.append(h)
        return self.fc_out(torch.relu(h)), torch.cat(acts, -1)


class NDFModel(nn.Module):
    """The whole field. ``encode`` once per cloud, then ``occupancy`` / ``point_descriptors`` per query."""

    def __init__(self, cfg: NDFConfig | None = None):
        super().__init__()
        self.cfg = cfg or NDFConfig()
        self.encoder = VNPointNetEncoder(self.cfg)
        self.decoder = InvariantDecoder(self.cfg)

    @property
    def descriptor_dim(self) -> int:
        """Feature size per query point."""
        return self.cfg.n_blocks * self.cfg.hidden

    def encode(self, cloud: torch.Tensor) -> EncodedCloud:
        """cloud: (N, 3) or (B, N, 3) in metres. Centres on the mean (translation invariance)."""
        cloud = check_cloud(cloud)
        squeeze = cloud.ndim == 2
        if squeeze:
            cloud = cloud.unsqueeze(0)
        centre = cloud.mean(1)
        points = (cloud - centre[:, None]) * self.cfg.coord_scale
        frame = principal_frame(points) if self.cfg.frame == "pca" else None
        latent, point_feats = self.encoder(points)
        local = point_feats is not None
        enc = EncodedCloud(latent=latent, centre=centre, frame=frame, points=points if local else None,
                           point_feats=point_feats)
        return enc if self.training else self.settle_frame(enc, cloud)

    def settle_frame(self, enc: EncodedCloud, cloud: torch.Tensor) -> EncodedCloud:
        """``enc`` with its latent frame settled on ``cloud`` ((N, 3) or (B, N, 3) metres, the cloud it
        encodes) as ``cfg.frame_fit`` says; unchanged for "none" and for a principal frame. Any earlier turn
        is dropped first (an encoding whose latent was changed, e.g. averaged, is settled afresh)."""
        enc = replace(enc, turn=None)
        if self.cfg.frame_fit == "spin" and enc.frame is None:
            enc = replace(enc, turn=fit_spin(self.signed_distance, enc, cloud))
        return enc

    def decoder_frame(self, enc: EncodedCloud) -> torch.Tensor:
        """(B, 3, 3) the frame the decoder reads queries in (columns: world directions)."""
        return self.decoder.canonical_frame(enc.latent, enc.turn) if enc.frame is None else enc.frame

    def _decode(self, enc: EncodedCloud, query: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if query.ndim == 2:
            query = query.unsqueeze(0)
        q = (query - enc.centre[:, None]) * self.cfg.coord_scale
        latent, frame, points, feats, turn = enc.latent, enc.frame, enc.points, enc.point_feats, enc.turn
        if latent.shape[0] == 1 and q.shape[0] > 1:
            B = q.shape[0]
            latent = latent.expand(B, -1, -1)
            frame = None if frame is None else frame.expand(B, -1, -1)
            turn = None if turn is None else turn.expand(B, -1, -1)
            points = None if points is None else points.expand(B, -1, -1)
            feats = None if feats is None else feats.expand(B, -1, -1, -1)
        return self.decoder(q, latent, frame, points, feats, turn)

    def decoder_context(self, enc: EncodedCloud) -> DecoderContext:
        """The decoder's cloud-only terms, computed once per encoded cloud (see :class:`DecoderContext`)."""
        return self.decoder.context(enc.latent, enc.frame, enc.centre, enc.points, enc.point_feats, enc.turn)

    def context_descriptors(self, ctx: DecoderContext, query: torch.Tensor) -> torch.Tensor:
        """:meth:`point_descriptors` from a :class:`DecoderContext`: (B, Q, D), each L2-normalised; query
        (B, Q, 3) or (Q, 3) metres, world frame. Equal to it up to float32 round-off, and cheaper: the
        latent's terms are folded once per cloud, not once per query batch."""
        if query.ndim == 2:
            query = query.unsqueeze(0)
        acts = self.decoder.activations((query - ctx.centre[:, None]) * self.cfg.coord_scale, ctx)
        return acts / acts.norm(dim=-1, keepdim=True).clamp_min(1e-8)

    def signed_distance(self, enc: EncodedCloud, query: torch.Tensor) -> torch.Tensor:
        """Predicted signed distance (B, Q) in metres (negative inside), truncated in training."""
        return self._decode(enc, query)[0][..., 0] / self.cfg.coord_scale

    def occupancy_logits(self, enc: EncodedCloud, query: torch.Tensor) -> torch.Tensor:
        """Logits (B, Q) of occupancy at query points (B, Q, 3) or (Q, 3), metres, world frame."""
        return (self.cfg.iso_level_m - self.signed_distance(enc, query)) / self.cfg.occupancy_temperature_m

    def point_descriptors(self, enc: EncodedCloud, query: torch.Tensor) -> torch.Tensor:
        """Per-point descriptors (B, Q, D), each L2-normalised; query (B, Q, 3) metres, world frame."""
        acts = self._decode(enc, query)[1]
        return acts / acts.norm(dim=-1, keepdim=True).clamp_min(1e-8)

    def forward(self, cloud: torch.Tensor, query: torch.Tensor, descriptors: bool = False) -> tuple[torch.Tensor, ...]:
        """(occupancy logits (B, Q), signed distance (B, Q) metres) for training; ``descriptors``: and the
        unit per-point descriptors (B, Q, D) of :meth:`point_descriptors`."""
        heads, acts = self._decode(self.encode(cloud), query)
        sdf = heads[..., 0] / self.cfg.coord_scale
        if descriptors:
            return -sdf / self.cfg.occupancy_temperature_m, sdf, acts / acts.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        return -sdf / self.cfg.occupancy_temperature_m, sdf


def check_cloud(cloud: torch.Tensor, name: str = "cloud", min_points: int = 8) -> torch.Tensor:
    """Validate a point cloud tensor (N, 3) or (B, N, 3): enough points, finite values."""
    if not isinstance(cloud, torch.Tensor):
        raise InvalidInputError(name, type(cloud).__name__, "a torch.Tensor of shape (N, 3) or (B, N, 3)")
    if cloud.ndim not in (2, 3) or cloud.shape[-1] != 3:
        raise InvalidInputError(name, f"shape {tuple(cloud.shape)}", "shape (N, 3) or (B, N, 3)")
    if cloud.shape[-2] < min_points:
        raise InvalidInputError(name, f"{cloud.shape[-2]} points", f"at least {min_points} points")
    if not torch.isfinite(cloud).all():
        raise InvalidInputError(name, "NaN or inf values", "finite coordinates")
    return cloud
