"""The pose descriptor psi(T | P) and the query point sets it is evaluated on.

psi(T | P): place a fixed set of query points (expressed in the query frame) at pose
``T_world_query``, evaluate the NDF conditioned on cloud P at those points, L2-normalise each
point's activation vector and flatten; dividing by sqrt(Q) makes the whole descriptor unit norm.
Two poses are compared by the Euclidean distance of their descriptors (in [0, 2]).

The encoder part depends on the cloud alone: :func:`encode_cloud` encodes each cloud once per process and
model (cached by content) together with the decoder's cloud-only terms (:class:`DecoderContext`), which
every :class:`DescriptorField` built on that cloud then reuses, for every skill and demo that looks at it.
"""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from nodtamp.errors import InvalidInputError
from nodtamp.geometry_torch import transform_points_torch
from nodtamp.ndf.model import DecoderContext, EncodedCloud, NDFModel, check_cloud

# The Panda hand around its tool centre point (TCP, between the fingertips): z = approach (along
# the fingers, into the object), y = closing direction. The box covers both fingers (up to 4 cm
# from the TCP at full opening), the fingertips and the palm, so the descriptor "sees" what the
# fingers would enclose. Metres.
GRIPPER_BOX_LOW = np.array([-0.012, -0.045, -0.065])
GRIPPER_BOX_HIGH = np.array([0.012, 0.045, 0.012])


def gripper_query_points(n: int = 200, seed: int = 0) -> np.ndarray:
    """(n, 3) points in the Panda hand's box, in the TCP frame (fixed by seed)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(GRIPPER_BOX_LOW, GRIPPER_BOX_HIGH, size=(n, 3))


def object_query_points(cloud_world: np.ndarray, T_world_query: np.ndarray, n: int = 200, seed: int = 0,
                        jitter_m: float = 0.005) -> np.ndarray:
    """(n, 3) points on and around an in-hand object, in the query frame.

    Subsampled from the object's own cloud (world frame) with a little jitter so the set also
    covers the space just around the surface, where contact with the target happens.
    """
    cloud_world = np.asarray(cloud_world, dtype=float)
    if cloud_world.ndim != 2 or cloud_world.shape[1] != 3 or len(cloud_world) < 8:
        raise InvalidInputError("cloud_world", f"shape {cloud_world.shape}", "(N >= 8, 3) points")
    rng = np.random.default_rng(seed)
    pts = cloud_world[rng.choice(len(cloud_world), size=n, replace=len(cloud_world) < n)]
    pts = pts + rng.normal(scale=jitter_m, size=pts.shape)
    T_query_world = np.linalg.inv(T_world_query)
    return pts @ T_query_world[:3, :3].T + T_query_world[:3, 3]


def contact_region_points(in_hand_world: np.ndarray, target_world: np.ndarray, radius: float = 0.05,
                          min_points: int = 32) -> np.ndarray:
    """The in-hand object's points within ``radius`` metres of the target cloud (both (N, 3), world).

    For a long in-hand object (a frame whose peg goes into a stand) most of it is far from the
    target, where the target's field is flat and uninformative; the constraint lives where the
    two meet. Falls back to the ``min_points`` nearest points when few lie within the radius.
    """
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.asarray(target_world)).query(np.asarray(in_hand_world))
    keep = d <= radius
    if keep.sum() < min_points:
        keep = np.zeros(len(d), dtype=bool)
        keep[np.argsort(d)[:min_points]] = True
    return np.asarray(in_hand_world)[keep]


def centroid_frame(cloud_world: np.ndarray) -> np.ndarray:
    """The appendix's reference frame of an object: identity rotation at the cloud's mean, (4, 4)."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(cloud_world, dtype=float).mean(0)
    return T


# Encoded clouds kept per model (least recently used dropped first): a solve sees each object's cloud in
# several skills (a pick, then the place that holds the same object, each looked ahead once).
ENCODE_CACHE_SIZE = 32
_ENCODE_CACHE: weakref.WeakKeyDictionary[NDFModel, OrderedDict] = weakref.WeakKeyDictionary()
_ENCODE_STATS: weakref.WeakKeyDictionary[NDFModel, dict[str, int]] = weakref.WeakKeyDictionary()


def weights_version(model: NDFModel) -> tuple[int, ...]:
    """In-place-update counters of the model's tensors: any optimiser step or ``load_state_dict`` bumps one."""
    return tuple(t._version for t in model.state_dict(keep_vars=True).values())


def encode_cloud(model: NDFModel, cloud: torch.Tensor) -> tuple[EncodedCloud, DecoderContext]:
    """``model.encode(cloud)`` and its :class:`DecoderContext`, without gradient, cached by content.

    cloud: (N, 3) or (B, N, 3) metres (checked). The same cloud (equal bytes, dtype and shape) for the same
    model and weights is encoded once per process: every skill of a solve that looks at one observed
    object reuses its encoding. The cache is keyed by the model object and checked against its weights'
    in-place-update counters, so a model trained or reloaded after an encoding is encoded afresh.
    """
    check_cloud(cloud)
    arr = cloud.detach().cpu().contiguous().numpy()
    key = (str(arr.dtype), arr.shape, hashlib.blake2b(arr.tobytes(), digest_size=16).digest())
    version = weights_version(model)
    cache = _ENCODE_CACHE.setdefault(model, OrderedDict())
    stats = _ENCODE_STATS.setdefault(model, {"hits": 0, "misses": 0})
    hit = cache.get(key)
    if hit is not None and hit[0] == version:
        cache.move_to_end(key)
        stats["hits"] += 1
        return hit[1], hit[2]
    stats["misses"] += 1
    with torch.no_grad():
        enc = model.encode(cloud)
        ctx = model.decoder_context(enc)
    cache[key] = (version, enc, ctx)
    while len(cache) > ENCODE_CACHE_SIZE:
        cache.popitem(last=False)
    return enc, ctx


def clear_encode_cache() -> None:
    """Forget every cached encoding (:func:`encode_cloud`) and its counts."""
    _ENCODE_CACHE.clear()
    _ENCODE_STATS.clear()


def encode_cache_info(model: NDFModel) -> dict[str, int]:
    """``{"entries", "hits", "misses"}`` of :func:`encode_cloud` for ``model`` since the last clear: misses
    are the clouds actually encoded."""
    stats = _ENCODE_STATS.get(model, {"hits": 0, "misses": 0})
    return {"entries": len(_ENCODE_CACHE.get(model, ())), **stats}


@dataclass(frozen=True)
class DescriptorField:
    """An NDF conditioned on one observed cloud: evaluate psi(T | P) for batches of poses.

    model: the trained NDF; encoded: the cloud's latent (computed once); query_points: (Q, 3)
    in the query frame; context: the decoder's cloud-only terms (:class:`DecoderContext`; None: the
    reference path, :meth:`NDFModel.point_descriptors`, the same numbers up to float32 round-off).
    """

    model: NDFModel
    encoded: EncodedCloud
    query_points: torch.Tensor
    context: DecoderContext | None = None

    @classmethod
    def build(cls, model: NDFModel, cloud: np.ndarray | torch.Tensor, query_points: np.ndarray | torch.Tensor,
              dtype: torch.dtype = torch.float32, cached: bool = True) -> DescriptorField:
        """The field of ``model`` on ``cloud`` (N, 3) metres at ``query_points`` (Q, 3). ``cached``: the
        encoding from :func:`encode_cloud` and the folded decoder path; False encodes afresh and evaluates
        by the reference path (:meth:`NDFModel.point_descriptors`), for checks."""
        cloud_t = torch.as_tensor(np.asarray(cloud) if not isinstance(cloud, torch.Tensor) else cloud, dtype=dtype)
        check_cloud(cloud_t)
        q = torch.as_tensor(query_points, dtype=dtype)
        if q.ndim != 2 or q.shape[1] != 3 or len(q) == 0:
            raise InvalidInputError("query_points", f"shape {tuple(q.shape)}", "(Q >= 1, 3)")
        if not torch.isfinite(q).all():
            raise InvalidInputError("query_points", "NaN or inf values", "finite coordinates")
        if cached:
            enc, ctx = encode_cloud(model, cloud_t)
            return cls(model=model, encoded=enc, query_points=q, context=ctx)
        with torch.no_grad():
            enc = model.encode(cloud_t)
        return cls(model=model, encoded=enc, query_points=q)

    def with_query_points(self, query_points: torch.Tensor) -> DescriptorField:
        """The same conditioned field on other query points (Q', 3) in the query frame."""
        return DescriptorField(model=self.model, encoded=self.encoded, query_points=query_points,
                               context=self.context)

    @property
    def dim(self) -> int:
        return self.query_points.shape[0] * self.model.descriptor_dim

    def __call__(self, T_world_query: torch.Tensor) -> torch.Tensor:
        """Descriptors (B, Q*D), unit norm, for poses (B, 4, 4) or (4, 4) (differentiable in T)."""
        squeeze = T_world_query.ndim == 2
        T = T_world_query.unsqueeze(0) if squeeze else T_world_query
        pts = transform_points_torch(T.to(self.query_points.dtype), self.query_points)  # (B, Q, 3)
        if self.context is None:
            d = self.model.point_descriptors(self.encoded, pts)
        else:
            d = self.model.context_descriptors(self.context, pts)
        z = d.flatten(1) / (self.query_points.shape[0] ** 0.5)
        return z[0] if squeeze else z


def descriptor(model: NDFModel, cloud: np.ndarray, T_world_query: np.ndarray, query_points: np.ndarray) -> np.ndarray:
    """psi(T | P) as numpy: (Q*D,) for one pose (4, 4) or (B, Q*D) for (B, 4, 4)."""
    field = DescriptorField.build(model, cloud, query_points)
    T = torch.as_tensor(np.asarray(T_world_query), dtype=torch.float32)
    with torch.no_grad():
        return field(T).numpy()
