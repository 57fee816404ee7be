"""Obstacles from perceived point clouds: voxel occupancy merged into boxes, loaded as PyBullet bodies.

Obstacle representation (:func:`voxel_boxes`)
    Each cloud is voxelised on a world-aligned grid of edge ``voxel_size_m`` (default 1 cm): a voxel is
    occupied when a point falls into it. A morphological closing (3x3x3 cube) fills pinholes left by
    sparse sampling (gaps up to 2 voxels wide are bridged; openings wider than that -- a bin's top, the
    cabinet's side opening -- stay open). Occupied voxels are merged greedily into disjoint axis-aligned
    boxes (runs along z, then y, then x), optionally inflated by ``inflate_m`` on every side, clipped to
    z >= 1 mm (the table top), and loaded as one PyBullet body whose single link is a compound of those
    boxes. So containers stay open (a hand fits between a bin's walls above its floor), unlike a convex
    hull. Resolution: a surface is represented up to one voxel thick and up to one voxel beyond the true
    surface (conservative by <= ``voxel_size_m``); unseen (occluded) parts of an object are not
    obstacles. The object frame of a perceived object is the world frame it was perceived in (its
    cloud's frame), so its initial pose ``T_world_obj`` is the identity.

The table (``TABLE``, top at ``TABLE_TOP_Z``) is robot workspace knowledge, not perception: it is the
box of ``nodtamp.sim.client.PhysicsClient``.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet as p

from nodtamp.errors import InvalidInputError

__all__ = ["DEFAULT_VOXEL_M", "TABLE", "TABLE_TOP_Z", "ObstacleModel", "voxel_boxes"]

DEFAULT_VOXEL_M = 0.01
TABLE = "table"
TABLE_TOP_Z = 0.0
# Boxes of perceived objects start this far above the table top, so an object resting on the table (or
# held at its grasp) does not touch the table in the model.
_TABLE_CLEARANCE_M = 0.001


@dataclass(frozen=True, eq=False)
class ObstacleModel:
    """The collision model of one perceived object: disjoint axis-aligned boxes in its object frame.

    Fields:
        name, category: from the point cloud.
        box_lower, box_upper: (B, 3) box corners in metres, object frame (the world frame the cloud was
            perceived in).
        voxel_size_m: voxel edge of the occupancy grid the boxes were merged from.
        n_voxels: occupied voxels (after hole closing).
        n_points: points of the source cloud.
    """

    name: str
    category: str
    box_lower: np.ndarray
    box_upper: np.ndarray
    voxel_size_m: float
    n_voxels: int
    n_points: int

    @property
    def n_boxes(self) -> int:
        return len(self.box_lower)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which object-frame points (N, 3) lie inside a box."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        inside = (pts[:, None, :] >= self.box_lower[None]) & (pts[:, None, :] <= self.box_upper[None])
        return inside.all(axis=2).any(axis=1)


# ------------------------------------------------------------------------------------------------ voxels


def _merge_voxels(occ: np.ndarray) -> list[tuple[int, int, int, int, int, int]]:
    """Greedy disjoint box cover of a boolean grid: (i0, j0, k0, i1, j1, k1) half-open index boxes."""
    left = occ.copy()
    nx, ny, nz = occ.shape
    out = []
    for i, j, k in np.argwhere(occ):
        if not left[i, j, k]:
            continue
        k1 = k + 1
        while k1 < nz and left[i, j, k1]:
            k1 += 1
        j1 = j + 1
        while j1 < ny and left[i, j1, k:k1].all():
            j1 += 1
        i1 = i + 1
        while i1 < nx and left[i1, j:j1, k:k1].all():
            i1 += 1
        left[i:i1, j:j1, k:k1] = False
        out.append((int(i), int(j), int(k), int(i1), int(j1), int(k1)))
    return out


def voxel_boxes(
    points: np.ndarray,
    voxel_size_m: float = DEFAULT_VOXEL_M,
    *,
    close_holes: bool = True,
    inflate_m: float = 0.0,
    min_z: float | None = TABLE_TOP_Z + _TABLE_CLEARANCE_M,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Occupancy voxelisation of a point cloud merged into boxes (see the module docstring).

    Args:
        points: (N, 3) points in metres.
        voxel_size_m: voxel edge on a grid aligned with the frame's origin.
        close_holes: morphological closing with a 3x3x3 cube (fills pinholes; bridges gaps <= 2 voxels).
        inflate_m: grow every box by this much on each side (a conservative margin, metres).
        min_z: clip box bottoms to this height (None: no clipping).

    Returns: (box_lower (B, 3), box_upper (B, 3), number of occupied voxels).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InvalidInputError("points", f"array of shape {pts.shape}", "finite points of shape (N, 3), N >= 1")
    if not (np.isfinite(voxel_size_m) and 0.002 <= voxel_size_m <= 0.1):
        raise InvalidInputError("voxel_size_m", voxel_size_m, "a voxel edge in [0.002, 0.1] metres")
    if not (np.isfinite(inflate_m) and 0.0 <= inflate_m <= 0.1):
        raise InvalidInputError("inflate_m", inflate_m, "an inflation in [0, 0.1] metres")
    keys = np.floor(pts / voxel_size_m).astype(np.int64)
    pad = 2
    origin = keys.min(axis=0) - pad
    idx = keys - origin
    occ = np.zeros(tuple(idx.max(axis=0) + 1 + pad), dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if close_holes:
        from scipy.ndimage import binary_closing

        occ = binary_closing(occ, structure=np.ones((3, 3, 3), dtype=bool))
    boxes = np.array(_merge_voxels(occ), dtype=np.int64).reshape(-1, 6)
    lower = (boxes[:, :3] + origin) * voxel_size_m - inflate_m
    upper = (boxes[:, 3:] + origin) * voxel_size_m + inflate_m
    if min_z is not None:
        lower[:, 2] = np.maximum(lower[:, 2], min_z)
        keep = upper[:, 2] > lower[:, 2] + 1e-6
        lower, upper = lower[keep], upper[keep]
    return lower, upper, int(occ.sum())


def _load_box_body(client: int, lower: np.ndarray, upper: np.ndarray, visual: bool) -> int:
    """A static PyBullet body (one link, a compound of boxes) at the origin.

    Loaded from a temporary URDF: ``createCollisionShapeArray`` silently keeps only 16 shapes."""
    centres, sizes = (lower + upper) / 2, upper - lower
    lines = [
        '<?xml version="1.0"?>',
        '<robot name="perceived_obstacle">',
        '<link name="base">',
        '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
    ]
    for c, s in zip(centres, sizes, strict=True):
        geom = (
            f'<origin xyz="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}"/>'
            f'<geometry><box size="{s[0]:.6f} {s[1]:.6f} {s[2]:.6f}"/></geometry>'
        )
        lines.append(f"<collision>{geom}</collision>")
        if visual:
            lines.append(f'<visual>{geom}<material name="m"><color rgba="0.4 0.7 0.4 0.6"/></material></visual>')
    lines += ["</link>", "</robot>"]
    with tempfile.TemporaryDirectory(prefix="nodtamp_obstacle_") as d:
        path = os.path.join(d, "obstacle.urdf")
        with open(path, "w") as f:
            f.write("\n".join(lines))
        body = p.loadURDF(path, useFixedBase=True, physicsClientId=client)
    n_shapes = len(p.getCollisionShapeData(body, -1, physicsClientId=client))
    if n_shapes != len(lower):
        raise RuntimeError(f"PyBullet loaded {n_shapes} of {len(lower)} obstacle boxes")
    return body
