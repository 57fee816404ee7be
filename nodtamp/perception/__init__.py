"""Perception: depth -> segmented object point clouds (``clouds``) and point-cloud registration
(``registration``). Nothing here knows about tasks, ground truth or a simulator; rendering lives with
the backend that renders (``nodtamp.sim.render`` for PyBullet)."""

from __future__ import annotations

from nodtamp.perception.clouds import (
    CameraSpec,
    ObjectNotVisibleError,
    PointCloud,
    backproject,
    clouds_by_name,
    frame_points,
    intrinsics_from_fov,
    look_at,
    segment_point_clouds,
    voxel_downsample,
)
from nodtamp.perception.registration import (
    SHIFT_PRICE,
    chamfer_distance,
    coarse_register,
    register_clouds,
    register_local,
    rigid_fit,
)

__all__ = [
    "SHIFT_PRICE",
    "CameraSpec",
    "ObjectNotVisibleError",
    "PointCloud",
    "backproject",
    "chamfer_distance",
    "clouds_by_name",
    "coarse_register",
    "frame_points",
    "intrinsics_from_fov",
    "look_at",
    "register_clouds",
    "register_local",
    "rigid_fit",
    "segment_point_clouds",
    "voxel_downsample",
]
