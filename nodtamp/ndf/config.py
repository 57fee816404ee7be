"""``NDFConfig``: the architecture of one descriptor field (stored with its weights)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from nodtamp.errors import InvalidInputError

__all__ = ["FRAMES", "FRAME_FITS", "LOCAL_INVARIANTS", "NDFConfig"]

FRAMES = ("latent", "pca")
LOCAL_INVARIANTS = ("frame", "free")
FRAME_FITS = ("none", "spin")


@dataclass(frozen=True)
class NDFConfig:
    """Architecture of one NDF model.

    latent_channels: C, vector channels of the latent (C, 3).
    hidden: decoder width H; descriptor size per query point is ``n_blocks * H``.
    k: neighbours for the local edge features.
    coord_scale: metres -> network units (objects of ~0.1 m become ~1).
    fourier_scale: frequency (per network unit) of the sinusoidal embedding of the query invariants.
    iso_level_m: the predicted-distance level taken as the surface for occupancy, calibrated on
        training shapes after training (a field still blurrier than a 4 mm wall puts its best
        level slightly above zero).
    frame: the equivariant frame the decoder reads the query in. "latent": Gram-Schmidt of two
        learned latent directions (the weights shipped first). "pca": the cloud's principal axes,
        signed by the third moment along each. A near-symmetric shape (cabinet, bin, stand) has a
        near rank-1 latent, so the latent frame's second axis is noise: with the first cabinet
        weights it turned a median 139 deg between 512-point resamples of one cabinet in one
        pose, and in a 200-step probe the decoder could not fit
        even that one cabinet (training accuracy below the all-empty rate after 200 steps, where
        world coordinates fit it to 0.86). The principal axes are set by the whole cloud's
        spread; their signs are not (a symmetric shape's third moments are zero), so the decoder
        reads the query's unsigned coordinates along them. See ``nodtamp.bench.ndf_diagnostics``.
    local_channels: C_l, vector channels kept per cloud point and read at each query from its
        ``local_k`` nearest points (the "local" design, :mod:`nodtamp.ndf.local_features`); 0: the
        global design (one latent per cloud, the first shipped weights).
    local_invariants: how the decoder reads the local features: "frame", their coordinates (and the
        query's offset from its patch) in the decoder frame F; "free", without any global frame: the
        offset's products with each feature vector, their squared norms and the products of consecutive
        channels (a frame that turns between views of one object does not reach these).
    frame_fit: how the latent frame is settled on each encoded cloud (inference only, never in training):
        "none", as the latent gives it; "spin", turned about its first axis to where the decoder's own
        signed distance is smallest at the cloud's points (:mod:`nodtamp.ndf.frame_fit`). The latent frame's
        first axis is steady between views, but its turn about that axis is not: the mug field's frame
        turned 34-142 deg from the demo's on 4 of the 9 perceived MugPicking test mugs, and the descriptors
        there differed as much as those of another view altogether. Settled by the field's reconstruction,
        8 of the 9 came within 10 deg.
    """

    latent_channels: int = 64
    edge_channels: int = 32
    encoder_channels: int = 64
    encoder_layers: int = 3
    hidden: int = 96
    n_blocks: int = 3
    k: int = 10
    coord_scale: float = 10.0
    fourier_scale: float = 5.0
    occupancy_temperature_m: float = 0.002
    iso_level_m: float = 0.0
    frame: str = "latent"
    local_channels: int = 0
    local_k: int = 8
    local_invariants: str = "frame"
    frame_fit: str = "none"

    def __post_init__(self):
        if self.frame not in FRAMES:
            raise InvalidInputError("NDFConfig.frame", self.frame, f"one of {FRAMES}")
        if self.local_channels < 0 or self.local_k < 1:
            raise InvalidInputError("NDFConfig.local_channels / local_k", (self.local_channels, self.local_k),
                                    "local_channels >= 0 (0: global design) and local_k >= 1")
        if self.local_invariants not in LOCAL_INVARIANTS:
            raise InvalidInputError("NDFConfig.local_invariants", self.local_invariants, f"one of {LOCAL_INVARIANTS}")
        if self.frame_fit not in FRAME_FITS:
            raise InvalidInputError("NDFConfig.frame_fit", self.frame_fit, f"one of {FRAME_FITS}")

    @property
    def design(self) -> str:
        """``"global"`` (one latent per cloud), ``"local"`` or ``"local-free"`` (per-point features read at
        the query, in the decoder frame or frame-free)."""
        if self.local_channels == 0:
            return "global"
        return "local-free" if self.local_invariants == "free" else "local"

    def to_dict(self) -> dict:
        return asdict(self)
