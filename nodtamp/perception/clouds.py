"""Depth to point clouds: pinhole cameras, back-projection, per-object fusion, noise, downsampling.

Back-projection follows ``CameraFrame``'s OpenCV convention (x right, y down, z forward, integer pixel
centres): a pixel (u = column, v = row) with metric depth d maps to ``p_world = R K^-1 (u d, v d, d) + t``
with ``T_world_camera = [[R, t], [0, 1]]``. :func:`segment_point_clouds` fuses, per object, the pixels of
every frame whose segmentation id belongs to the object (``Observation.masks``), optionally adds Gaussian
depth noise, voxel-downsamples and draws exactly N points. Nothing here knows about tasks or renders
anything: the frames come from a backend (PyBullet's renderer is ``nodtamp.sim.render``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from nodtamp.backend import CameraFrame, Observation, check_pose_array
from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError

__all__ = [
    "CameraSpec",
    "ObjectNotVisibleError",
    "PointCloud",
    "backproject",
    "clouds_by_name",
    "frame_points",
    "intrinsics_from_fov",
    "look_at",
    "segment_point_clouds",
    "voxel_downsample",
]


class ObjectNotVisibleError(NodTampError, ValueError):
    """An object has too few distinct observed points in every camera to make a point cloud.

    ``n_points``: distinct points after masking and downsampling; ``n_pixels``: the masked depth pixels
    they came from (several views of one spot, or a sliver of pixels, fall into few distinct points)."""

    def __init__(
        self, name: str, n_points: int, min_points: int, cameras: Iterable[str], n_pixels: int | None = None
    ):
        self.object_name = name
        self.n_points, self.n_pixels, self.min_points = n_points, n_pixels, min_points
        seen = f"{n_points} distinct points" + (f" (from {n_pixels} pixels)" if n_pixels is not None else "")
        super().__init__(
            f"object {name!r} is not visible: {seen} in cameras {sorted(cameras)}, expected >= "
            f"{min_points}; move the cameras or the robot, or pass skip_missing=True"
        )


@dataclass(frozen=True, eq=False)
class PointCloud:
    """A segmented object point cloud.

    Fields:
        name: object name (the key of ``Observation.masks``).
        category: object category (e.g. ``"mug"``), "" when unknown.
        points: (N, 3) float32 points in the world frame (metres).
    """

    name: str
    category: str
    points: np.ndarray

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InvalidInputError("PointCloud.points", f"array of shape {pts.shape}", "shape (N, 3)")
        if not np.all(np.isfinite(pts)):
            raise InvalidInputError("PointCloud.points", "points with NaN or inf", "finite points")
        pts = pts.copy()
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) mean point (metres)."""
        return self.points.mean(axis=0).astype(float)

    def moved(self, T: np.ndarray) -> PointCloud:
        """The same object's cloud moved rigidly by ``T`` (4, 4), world frame (a plan carried it there)."""
        pts = np.asarray(self.points, dtype=float) @ T[:3, :3].T + T[:3, 3]
        return PointCloud(self.name, self.category, pts.astype(np.float32))


# ------------------------------------------------------------------------------------------------ cameras


def intrinsics_from_fov(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """(3, 3) K with square pixels, vertical field of view ``fov_y_deg`` and the principal point at the
    image centre ((W - 1) / 2, (H - 1) / 2 with integer pixel centres)."""
    if not (0 < fov_y_deg < 180):
        raise InvalidInputError("fov_y_deg", fov_y_deg, "a vertical field of view in (0, 180) degrees")
    f = height / (2 * math.tan(math.radians(fov_y_deg) / 2))
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` (4, 4) in the OpenCV convention for a camera at ``eye`` looking at ``target``,
    with the image's up direction as close to ``up`` as possible."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise InvalidInputError("target", target.tolist(), "a point different from eye")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InvalidInputError("up", up.tolist(), "a direction not parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y points down, i.e. against ``up``
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass(frozen=True, eq=False)
class CameraSpec:
    """A pinhole camera: ``name``, image ``width`` x ``height`` pixels, intrinsics ``K`` (3, 3), pose
    ``T_world_camera`` (4, 4, OpenCV axes) and clipping planes ``near``/``far`` (metres)."""

    name: str
    width: int
    height: int
    K: np.ndarray
    T_world_camera: np.ndarray
    near: float = 0.05
    far: float = 3.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InvalidInputError("CameraSpec size", (self.width, self.height), "positive width and height")
        if not (0 < self.near < self.far):
            raise InvalidInputError("CameraSpec near/far", (self.near, self.far), "0 < near < far (metres)")
        object.__setattr__(self, "K", np.array(self.K, dtype=float))
        object.__setattr__(
            self, "T_world_camera", check_pose_array("CameraSpec.T_world_camera", self.T_world_camera)
        )

    @classmethod
    def looking_at(
        cls,
        name: str,
        eye: np.ndarray,
        target: np.ndarray,
        width: int = 320,
        height: int = 240,
        fov_y_deg: float = 50.0,
        near: float = 0.05,
        far: float = 3.0,
    ) -> CameraSpec:
        """A camera at ``eye`` looking at ``target`` (world, metres) with a vertical FOV in degrees."""
        return cls(
            name,
            width,
            height,
            intrinsics_from_fov(width, height, fov_y_deg),
            look_at(eye, target),
            near,
            far,
        )


# ------------------------------------------------------------------------------------------------ clouds


def backproject(
    depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """World points (M, 3) float64 of the pixels with finite depth (and ``mask`` True, (H, W) bool):
    ``p = R K^-1 (u d, v d, d) + t`` with u = column, v = row."""
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    d = depth[v, u]
    pix = np.stack([u * d, v * d, d], axis=1)
    p_cam = pix @ np.linalg.inv(np.asarray(K, dtype=float)).T
    T = np.asarray(T_world_camera, dtype=float)
    return p_cam @ T[:3, :3].T + T[:3, 3]


def frame_points(
    frame: CameraFrame, ids: Iterable[int], noise_sigma_m: float = 0.0, rng: np.random.Generator | None = None
) -> np.ndarray:
    """World points (M, 3) of the pixels of ``frame`` whose segmentation id is in ``ids``; with
    ``noise_sigma_m`` > 0, Gaussian noise of that standard deviation (metres) is added to the depth."""
    mask = np.isin(frame.segmentation, np.fromiter(ids, dtype=np.int64))
    depth = frame.depth
    if noise_sigma_m > 0:
        rng = np.random.default_rng() if rng is None else rng
        depth = depth + rng.normal(0.0, noise_sigma_m, size=depth.shape).astype(np.float32)
    return backproject(depth, frame.K, frame.T_world_camera, mask)


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel_size`` metres (the mean of its points), (M', 3)."""
    pts = np.asarray(points, dtype=np.float64)
    if voxel_size <= 0 or len(pts) == 0:
        return pts
    keys = np.floor(pts / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, pts)
    return sums / counts[:, None]


def segment_point_clouds(
    observation: Observation,
    n_points: int = 1500,
    *,
    names: Iterable[str] | None = None,
    noise_sigma_m: float = 0.0,
    voxel_size: float = 0.003,
    rng: np.random.Generator | int | None = 0,
    min_points: int = 30,
    skip_missing: bool = False,
) -> dict[str, PointCloud]:
    """Per-object world-frame point clouds fused over every camera of ``observation``.

    For each object (``names``, default all of ``observation.masks``): back-project its pixels in every
    frame (with Gaussian depth noise ``noise_sigma_m`` metres if > 0), voxel-downsample (``voxel_size``
    metres; 0 disables it) so views that overlap do not weigh more, then draw exactly ``n_points`` points
    (without replacement when enough, else with replacement). Objects with fewer than ``min_points``
    distinct observed points (after masking and downsampling, before the draw) raise
    :class:`ObjectNotVisibleError` unless ``skip_missing``.

    Returns: name -> :class:`PointCloud` with (n_points, 3) float32 points.
    """
    if not isinstance(observation, Observation):
        raise InvalidInputError("observation", type(observation).__name__, "a nodtamp.backend.Observation")
    if n_points <= 0:
        raise InvalidInputError("n_points", n_points, "a number of points > 0")
    if noise_sigma_m < 0:
        raise InvalidInputError("noise_sigma_m", noise_sigma_m, "a standard deviation >= 0 (metres)")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    wanted = list(observation.masks) if names is None else list(names)
    out: dict[str, PointCloud] = {}
    for name in wanted:
        if name not in observation.masks:
            raise UnknownNameError("object", name, observation.masks)
        ids = observation.masks[name]
        parts = [frame_points(f, ids, noise_sigma_m, gen) for f in observation.frames]
        pts = np.concatenate(parts) if parts else np.zeros((0, 3))
        n_pixels = len(pts)
        pts = voxel_downsample(pts, voxel_size)
        # Count what was seen, not what will be drawn: the draw below repeats points to reach
        # ``n_points``, so a sliver of pixels (or one voxel seen by every camera) would otherwise pass.
        n_distinct = len(pts) if voxel_size > 0 else len(np.unique(pts, axis=0))
        if n_distinct < min_points:
            if skip_missing:
                continue
            raise ObjectNotVisibleError(
                name, n_distinct, min_points, [f.name for f in observation.frames], n_pixels=n_pixels
            )
        idx = gen.choice(len(pts), size=n_points, replace=len(pts) < n_points)
        out[name] = PointCloud(name, observation.categories.get(name, ""), pts[idx].astype(np.float32))
    return out


def clouds_by_name(clouds: Mapping[str, PointCloud]) -> dict[str, np.ndarray]:
    """name -> (N, 3) float32 points (plain arrays, e.g. to save with numpy)."""
    return {k: np.asarray(v.points) for k, v in clouds.items()}
