"""Depth to point clouds: pinhole cameras, rendering, back-projection, per-object fusion, noise, downsampling.

Back-projection follows ``CameraFrame``'s OpenCV convention (x right, y down, z forward, integer pixel
centres): a pixel (u = column, v = row) with metric depth d maps to ``p_world = R K^-1 (u d, v d, d) + t``
with ``T_world_camera = [[R, t], [0, 1]]``. :func:`segment_point_clouds` fuses, per object, the pixels of
every frame whose segmentation id belongs to the object (``Observation.masks``), optionally adds Gaussian
depth noise, voxel-downsamples and draws exactly N points. Nothing here knows about tasks; rendering
(:func:`render_pybullet`) needs only a PyBullet client id and a :class:`CameraSpec`.

OpenGL conversion (for PyBullet's renderer): the OpenGL camera looks along its -z with y up, i.e.
``T_cv_gl = diag(1, -1, -1)``; the projection matrix built from K (:func:`opengl_projection_matrix`)
maps pixel centres exactly as PyBullet's TinyRenderer samples them, and depth-buffer values b in [0, 1]
become metric depth ``d = far near / (far - (far - near) b)`` (:func:`depth_buffer_to_metric`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from nodtamp.backend import CameraFrame, Observation, check_pose_array
from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.geometry import invert_pose

__all__ = [
    "coarse_register",
    "CameraSpec",
    "ObjectNotVisibleError",
    "PointCloud",
    "backproject",
    "chamfer_distance",
    "clouds_by_name",
    "depth_buffer_to_metric",
    "frame_points",
    "intrinsics_from_fov",
    "look_at",
    "opengl_projection_matrix",
    "opengl_view_matrix",
    "register_clouds",
    "register_local",
    "rigid_fit",
    "render_pybullet",
    "segment_point_clouds",
    "voxel_downsample",
]

_T_CV_GL = np.diag([1.0, -1.0, -1.0, 1.0])


class ObjectNotVisibleError(NodTampError, ValueError):
    """An object has too few depth pixels in every camera to make a point cloud."""

    def __init__(self, name: str, n_points: int, min_points: int, cameras: Iterable[str]):
        self.object_name = name
        super().__init__(
            f"object {name!r} is not visible: {n_points} pixels in cameras {sorted(cameras)}, expected >= "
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


def opengl_view_matrix(T_world_camera: np.ndarray) -> np.ndarray:
    """(4, 4) OpenGL view matrix (world -> OpenGL eye coordinates) of an OpenCV-convention camera pose.
    PyBullet expects it flattened column-major: ``M.T.ravel()``."""
    return invert_pose(check_pose_array("T_world_camera", T_world_camera) @ _T_CV_GL)


def opengl_projection_matrix(K: np.ndarray, width: int, height: int, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL projection matrix that makes PyBullet's TinyRenderer reproduce pinhole ``K`` exactly
    (integer pixel centres, row 0 at the top as PyBullet returns images). Flatten column-major for PyBullet.

    TinyRenderer samples pixels at integer screen coordinates, ``x_s = (x_ndc + 1) W / 2`` and
    ``y_s = (y_ndc + 1) H / 2``, and returns row ``v = H - 1 - y_s``; so column u is at
    ``x_ndc = 2 u / W - 1`` and row v at ``y_ndc = 1 - 2 (v + 1) / H`` (``tests/test_perception.py``
    checks a rendered plane back-projects to within 0.1 mm).
    """
    K = np.asarray(K, dtype=float)
    fx, fy, cx, cy, s = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    P = np.zeros((4, 4))
    # u = fx x/z + s y/z + cx, v = fy y/z + cy in OpenCV camera coordinates; OpenGL eye coordinates are
    # (x, -y, -z) and clip w = z.
    P[0, 0] = 2 * fx / width
    P[0, 1] = -2 * s / width
    P[0, 2] = 1 - 2 * cx / width
    P[1, 1] = 2 * fy / height
    P[1, 2] = 2 * (cy + 1) / height - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def depth_buffer_to_metric(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth-buffer values in [0, 1] -> metric depth along the optical axis (float32, metres);
    values at the far plane (nothing hit) become ``inf``."""
    b = np.asarray(buffer, dtype=np.float64)
    d = far * near / (far - (far - near) * b)
    d[b >= 1.0 - 1e-7] = np.inf
    return d.astype(np.float32)


def render_pybullet(client_id: int, camera: CameraSpec, shadows: bool = False) -> CameraFrame:
    """Render RGB, metric depth and body-id segmentation of ``camera`` in PyBullet client ``client_id``
    with the TinyRenderer (works headless in ``p.DIRECT``)."""
    import pybullet as p

    view = opengl_view_matrix(camera.T_world_camera)
    proj = opengl_projection_matrix(camera.K, camera.width, camera.height, camera.near, camera.far)
    _, _, rgba, depth, seg = p.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=view.T.ravel().tolist(),
        projectionMatrix=proj.T.ravel().tolist(),
        shadow=int(shadows),
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client_id,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
    depth_m = depth_buffer_to_metric(
        np.asarray(depth).reshape(camera.height, camera.width), camera.near, camera.far
    )
    seg = np.asarray(seg, dtype=np.int64).reshape(camera.height, camera.width)
    # Without the link-index flag PyBullet's ids are body ids (>= 0) and -1 for background.
    return CameraFrame(
        rgba[..., :3].copy(), depth_m, seg.astype(np.int32), camera.K, camera.T_world_camera, camera.name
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
    pixels raise :class:`ObjectNotVisibleError` unless ``skip_missing``.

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
        if len(pts) < min_points:
            if skip_missing:
                continue
            raise ObjectNotVisibleError(name, len(pts), min_points, [f.name for f in observation.frames])
        pts = voxel_downsample(pts, voxel_size)
        idx = gen.choice(len(pts), size=n_points, replace=len(pts) < n_points)
        out[name] = PointCloud(name, observation.categories.get(name, ""), pts[idx].astype(np.float32))
    return out


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (metres): the mean of the mean nearest-neighbour distances a -> b and
    b -> a, for point sets (N, 3) and (M, 3)."""
    from scipy.spatial import cKDTree

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        raise InvalidInputError("chamfer_distance inputs", (len(a), len(b)), "two non-empty point sets")
    d_ab = cKDTree(b).query(a)[0]
    d_ba = cKDTree(a).query(b)[0]
    return float(0.5 * (d_ab.mean() + d_ba.mean()))


def clouds_by_name(clouds: Mapping[str, PointCloud]) -> dict[str, np.ndarray]:
    """name -> (N, 3) float32 points (plain arrays, e.g. to save with numpy)."""
    return {k: np.asarray(v.points) for k, v in clouds.items()}


def rigid_fit(A: np.ndarray, B: np.ndarray, dof: str = "se3") -> np.ndarray:
    """Least-squares rigid ``T`` (4, 4) with ``T @ A[i] ~ B[i]`` for paired points A, B (N, 3).

    ``dof="se3"``: Kabsch; ``"xyz_yaw"``: rotation only about world z (upright objects), closed form;
    ``"xyz"``: translation only.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    ma, mb = A.mean(0), B.mean(0)
    a, b = A - ma, B - mb
    if dof == "xyz":
        R = np.eye(3)
    elif dof == "xyz_yaw":
        cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
        yaw = math.atan2(cross, float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
        c, s_ = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    elif dof == "se3":
        U, _, Vt = np.linalg.svd(a.T @ b)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
    else:
        raise UnknownNameError("pose family (dof)", dof, ("se3", "xyz_yaw", "xyz"))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, mb - R @ ma
    return T


def register_local(
    source: np.ndarray,
    target: np.ndarray,
    centre: np.ndarray,
    radius: float,
    *,
    dof: str = "xyz_yaw",
    iters: int = 30,
    pair_m: tuple[float, float] = (0.025, 0.006),
    min_pairs: int = 20,
    grid_m: float = 0.02,
) -> tuple[np.ndarray, float, int] | None:
    """Local ICP: the rigid correction ``T`` (4, 4, world) that moves the ball of ``source`` (N, 3) around
    ``centre`` (3,) -- one object's cloud already roughly in place -- onto the same ball of ``target``
    (M, 3), both balls ``radius`` metres.

    The target's ball follows the moving centre (re-cut every step) and points are paired both ways
    (source to target and target to source): where the source's end of a part (a peg's tip) lies short
    of the target's, the target's extra end pulls it along until the same length of the part, end
    included, lies in both balls -- one-way pairs would leave it anywhere along the part. Pairs farther
    apart than a gate are ignored; the gate shrinks from ``pair_m[0]`` to ``pair_m[1]`` metres over the
    first half of the iterations. The translation is then finished by a grid search within
    +-``grid_m`` (0 skips it) on the truncated two-way Chamfer distance of the balls (5 mm cap per
    point). Returns ``(T, cost_m, n_pairs)``: that distance at ``T`` (comparable between starts) and the
    pairs of the last ICP step; None when fewer than ``min_pairs`` pairs remain either way.
    """
    from scipy.spatial import cKDTree

    src, tgt = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if src.ndim != 2 or src.shape[1] != 3 or tgt.ndim != 2 or tgt.shape[1] != 3:
        raise InvalidInputError("register_local inputs", (src.shape, tgt.shape), "two (N, 3) point sets")
    centre = np.asarray(centre, dtype=float)
    src = src[np.linalg.norm(src - centre, axis=1) <= radius]
    if len(src) < min_pairs:
        return None
    tree_all = cKDTree(tgt)
    T = np.eye(4)
    n = 0
    for k in range(iters):
        gate = pair_m[0] + (pair_m[1] - pair_m[0]) * min(1.0, k / max(1, iters // 2))
        moved = src @ T[:3, :3].T + T[:3, 3]
        piece = tgt[tree_all.query_ball_point(T[:3, :3] @ centre + T[:3, 3], radius)]
        if len(piece) < min_pairs:
            return None
        d_st, j_st = cKDTree(piece).query(moved)
        d_ts, j_ts = cKDTree(moved).query(piece)
        keep_s, keep_t = d_st <= gate, d_ts <= gate
        n = int(min(keep_s.sum(), keep_t.sum()))
        if n < min_pairs:
            return None
        A = np.concatenate([moved[keep_s], moved[j_ts[keep_t]]])
        B = np.concatenate([piece[j_st[keep_s]], piece[keep_t]])
        T = rigid_fit(A, B, dof) @ T
    moved = src @ T[:3, :3].T + T[:3, 3]
    shift, cost = _best_translation(moved, tgt, T[:3, :3] @ centre + T[:3, 3], radius, grid_m)
    T[:3, 3] += shift
    return T, cost, n


SHIFT_PRICE = 0.01  # metres of truncated Chamfer distance per metre of shift in _best_translation


def _best_translation(
    src: np.ndarray, tgt: np.ndarray, centre: np.ndarray, radius: float, span_m: float,
    tau_m: float = 0.005, steps_m: tuple[float, ...] = (0.005, 0.001), max_points: int = 400,
) -> tuple[np.ndarray, float]:
    """Translation (3,) within +-``span_m`` (0: none) minimising the truncated two-way Chamfer distance
    between the balls of ``src`` and ``tgt`` around ``centre`` (the target's ball moving with the shift),
    coarse to fine over the grid ``steps_m``, and that distance (metres; points farther than ``tau_m``
    from any partner cost ``tau_m``)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    s_ball = src[np.linalg.norm(src - centre, axis=1) <= radius]
    cand = tgt[np.linalg.norm(tgt - centre, axis=1) <= radius + span_m + steps_m[0]]
    if len(s_ball) > max_points:
        s_ball = s_ball[rng.choice(len(s_ball), max_points, replace=False)]
    if len(cand) > 2 * max_points:
        cand = cand[rng.choice(len(cand), 2 * max_points, replace=False)]
    if len(s_ball) < 3 or len(cand) < 3:
        return np.zeros(3), 2 * tau_m
    tree_c, tree_s = cKDTree(cand), cKDTree(s_ball)

    def costs(ts: np.ndarray) -> np.ndarray:
        """The distance at each of the translations ``ts`` (G, 3), all in one batched tree query each way
        (a Python loop over the grid's 700+ translations was most of a registration's time)."""
        d1, _ = tree_c.query((s_ball[None] + ts[:, None]).reshape(-1, 3), distance_upper_bound=tau_m)
        c1 = np.minimum(d1, tau_m).reshape(len(ts), len(s_ball)).mean(1)
        # The target's ball moves with the shift: cand point j counts for shift g when within the radius.
        inside = np.linalg.norm(cand[None] - (centre + ts)[:, None], axis=2) <= radius  # (G, C)
        g, j = np.nonzero(inside)
        d2, _ = tree_s.query(cand[j] - ts[g], distance_upper_bound=tau_m)  # the shifted source, unshifted
        n = np.bincount(g, minlength=len(ts))
        c2 = np.bincount(g, weights=np.minimum(d2, tau_m), minlength=len(ts)) / np.maximum(n, 1)
        return np.where(n > 0, c1 + c2, 2 * tau_m)

    best, half = np.zeros(3), span_m
    for step in steps_m if span_m > 0 else ():
        ax = np.arange(-half, half + 1e-9, step)
        grid = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3) + best
        # A flat patch costs the same wherever it slides: a small price on the shift keeps it in place
        # (1 cm costs 0.1 mm of Chamfer distance) instead of drifting to the grid's first corner.
        score = costs(grid) + SHIFT_PRICE * np.linalg.norm(grid, axis=1)
        best = grid[int(np.argmin(score))]
        half = step
    return best, float(costs(best[None])[0])


def _registration_inputs(
    what: str, source: np.ndarray, target: np.ndarray, n_points: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Both clouds checked ((N >= 3, 3) each, else an error naming ``what``) and subsampled to at most
    ``n_points`` (seeded)."""
    src, tgt = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if src.ndim != 2 or src.shape[1] != 3 or tgt.ndim != 2 or tgt.shape[1] != 3 or len(src) < 3 or len(tgt) < 3:
        raise InvalidInputError(f"{what} inputs", (src.shape, tgt.shape), "two (N >= 3, 3) point sets")
    rng = np.random.default_rng(seed)
    src = src[rng.choice(len(src), min(n_points, len(src)), replace=False)]
    tgt = tgt[rng.choice(len(tgt), min(n_points, len(tgt)), replace=False)]
    return src, tgt


def coarse_register(
    source: np.ndarray,
    target: np.ndarray,
    *,
    turns_deg: Sequence[float] = tuple(range(0, 360, 15)),
    span_m: float = 0.04,
    step_m: float = 0.02,
    tau_m: float = 0.015,
    n_points: int = 400,
    keep: int = 3,
    seed: int = 0,
) -> list[tuple[float, np.ndarray]]:
    """Exhaustive coarse alignment of ``source`` (N, 3) onto ``target`` (M, 3): every turn about the
    vertical through the source's mean (``turns_deg``) times every shift of the aligned means on a grid
    within +-``span_m`` (``step_m`` apart), scored by the two-way Chamfer distance truncated at ``tau_m``
    (metres; of the grid's order, so that a thin part a grid step off still scores). Returns the
    ``keep`` best ``(cost_m, T_target_source)``, best first, one per turn: starts for a local
    registration where ICP from the aligned means alone falls into the wrong basin (a thin part seen
    from other sides than the source, its mean a few centimetres off)."""
    from scipy.spatial import cKDTree

    src, tgt = _registration_inputs("coarse_register", source, target, n_points, seed)
    mu_s, mu_t = src.mean(0), tgt.mean(0)
    tree_t, tree_s = cKDTree(tgt), cKDTree(src - mu_s)
    ax = np.arange(-span_m, span_m + 1e-9, step_m)
    shifts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    out = []
    for turn in turns_deg:
        a = np.radians(turn)
        R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        turned = (src - mu_s) @ R.T
        best = (np.inf, np.zeros(3))
        for t in shifts:
            d1, _ = tree_t.query(turned + mu_t + t, distance_upper_bound=tau_m)
            d2, _ = tree_s.query((tgt - mu_t - t) @ R, distance_upper_bound=tau_m)  # target in the source frame
            cost = float(np.minimum(d1, tau_m).mean() + np.minimum(d2, tau_m).mean())
            if cost < best[0]:
                best = (cost, t)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = mu_t + best[1] - R @ mu_s
        out.append((best[0], T))
    out.sort(key=lambda c: c[0])
    return out[:keep]


def register_clouds(
    source: np.ndarray, target: np.ndarray, *, n_yaw: int = 8, iters: int = 30, n_points: int = 600, seed: int = 0
) -> tuple[np.ndarray, float]:
    """Rigid registration ``T_target_source`` (4, 4) of a source cloud (N, 3) onto a target cloud (M, 3).

    Point-to-point ICP (Kabsch steps on nearest neighbours, symmetric: both directions' correspondences)
    from ``n_yaw`` starts rotated about world z around the aligned means -- tabletop objects rest upright,
    so their pose differs mostly by a yaw. Returns the best pose and its symmetric Chamfer distance
    (metres). Used by the shape-agnostic baselines: a different shape only aligns approximately.
    """
    from scipy.spatial import cKDTree

    src, tgt = _registration_inputs("register_clouds", source, target, n_points, seed)
    tree_t = cKDTree(tgt)
    mu_s, mu_t = src.mean(0), tgt.mean(0)
    best_T, best_d = np.eye(4), np.inf
    for k in range(n_yaw):
        a = 2 * np.pi * k / n_yaw
        c, s = np.cos(a), np.sin(a)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        t = mu_t - R @ mu_s
        for _ in range(iters):
            moved = src @ R.T + t
            _, i_st = tree_t.query(moved)
            _, i_ts = cKDTree(moved).query(tgt)
            T_fit = rigid_fit(np.concatenate([src, src[i_ts]]), np.concatenate([tgt[i_st], tgt]))
            R, t = T_fit[:3, :3], T_fit[:3, 3]
        moved = src @ R.T + t
        d = 0.5 * (tree_t.query(moved)[0].mean() + cKDTree(moved).query(tgt)[0].mean())
        if d < best_d:
            best_d = d
            best_T = np.eye(4)
            best_T[:3, :3], best_T[:3, 3] = R, t
    return best_T, float(best_d)
