"""The pose descriptor psi(T | P) and the query point sets it is evaluated on.

psi(T | P): place a fixed set of query points (expressed in the query frame) at pose
``T_world_query``, evaluate the NDF conditioned on cloud P at those points, L2-normalise each
point's activation vector and flatten; dividing by sqrt(Q) makes the whole descriptor unit norm.
Two poses are compared by the Euclidean distance of their descriptors (in [0, 2]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nodtamp.errors import InvalidInputError
from nodtamp.geometry_torch import transform_points_torch
from nodtamp.ndf.model import EncodedCloud, NDFModel, check_cloud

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


@dataclass(frozen=True)
class DescriptorField:
    """An NDF conditioned on one observed cloud: evaluate psi(T | P) for batches of poses.

    model: the trained NDF; encoded: the cloud's latent (computed once); query_points: (Q, 3)
    in the query frame.
    """

    model: NDFModel
    encoded: EncodedCloud
    query_points: torch.Tensor

    @classmethod
    def build(cls, model: NDFModel, cloud: np.ndarray | torch.Tensor, query_points: np.ndarray | torch.Tensor,
              dtype: torch.dtype = torch.float32) -> DescriptorField:
        cloud_t = torch.as_tensor(np.asarray(cloud) if not isinstance(cloud, torch.Tensor) else cloud, dtype=dtype)
        check_cloud(cloud_t)
        q = torch.as_tensor(query_points, dtype=dtype)
        if q.ndim != 2 or q.shape[1] != 3 or len(q) == 0:
            raise InvalidInputError("query_points", f"shape {tuple(q.shape)}", "(Q >= 1, 3)")
        if not torch.isfinite(q).all():
            raise InvalidInputError("query_points", "NaN or inf values", "finite coordinates")
        with torch.no_grad():
            enc = model.encode(cloud_t)
        return cls(model=model, encoded=enc, query_points=q)

    @property
    def dim(self) -> int:
        return self.query_points.shape[0] * self.model.descriptor_dim

    def __call__(self, T_world_query: torch.Tensor) -> torch.Tensor:
        """Descriptors (B, Q*D), unit norm, for poses (B, 4, 4) or (4, 4) (differentiable in T)."""
        squeeze = T_world_query.ndim == 2
        T = T_world_query.unsqueeze(0) if squeeze else T_world_query
        pts = transform_points_torch(T.to(self.query_points.dtype), self.query_points)  # (B, Q, 3)
        d = self.model.point_descriptors(self.encoded, pts)
        z = d.flatten(1) / (self.query_points.shape[0] ** 0.5)
        return z[0] if squeeze else z


def descriptor(model: NDFModel, cloud: np.ndarray, T_world_query: np.ndarray, query_points: np.ndarray) -> np.ndarray:
    """psi(T | P) as numpy: (Q*D,) for one pose (4, 4) or (B, Q*D) for (B, 4, 4)."""
    field = DescriptorField.build(model, cloud, query_points)
    T = torch.as_tensor(np.asarray(T_world_query), dtype=torch.float32)
    with torch.no_grad():
        return field(T).numpy()
