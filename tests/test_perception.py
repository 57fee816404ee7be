"""Perception: camera conventions, metric depth, back-projection, fusion, noise, Chamfer against the mesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nodtamp.backend import CameraFrame, Observation
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import make_pose, transform_points
from nodtamp.perception import (
    CameraSpec,
    ObjectNotVisibleError,
    PointCloud,
    backproject,
    chamfer_distance,
    coarse_register,
    depth_buffer_to_metric,
    frame_points,
    intrinsics_from_fov,
    look_at,
    register_local,
    render_pybullet,
    rigid_fit,
    segment_point_clouds,
    voxel_downsample,
)


def test_look_at_is_opencv_convention():
    T = look_at([1.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    z = T[:3, 2]
    np.testing.assert_allclose(z, np.array([-1.0, 0.0, -1.0]) / np.sqrt(2), atol=1e-12)
    assert T[2, 1] < 0  # image y (down) points away from world up
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_backproject_inverts_projection():
    rng = np.random.default_rng(0)
    K = intrinsics_from_fov(64, 48, 50.0)
    T = look_at([0.5, -0.4, 0.6], [0.0, 0.0, 0.0])
    pts_cam = np.column_stack(
        [rng.uniform(-0.1, 0.1, 30), rng.uniform(-0.1, 0.1, 30), rng.uniform(0.5, 1.0, 30)]
    )
    uvw = pts_cam @ K.T
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    # One pixel per point, at its exact (sub-pixel) location: check the formula p = R K^-1 (u d, v d, d) + t.
    d = pts_cam[:, 2]
    p = (np.column_stack([u * d, v * d, d]) @ np.linalg.inv(K).T) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(p, transform_points(T, pts_cam), atol=1e-12)
    depth = np.full((2, 3), np.inf, np.float32)
    depth[1, 2] = 2.0
    got = backproject(depth, np.eye(3), np.eye(4))
    np.testing.assert_allclose(got, [[4.0, 2.0, 2.0]])


def test_depth_buffer_to_metric():
    near, far = 0.1, 2.0
    z = np.array([0.1, 0.5, 1.9])
    b = (far / (far - near)) * (1 - near / z)  # OpenGL depth buffer in [0, 1]
    np.testing.assert_allclose(depth_buffer_to_metric(b, near, far), z, rtol=1e-5)
    assert np.isinf(depth_buffer_to_metric(np.array([1.0]), near, far)[0])


@pytest.fixture(scope="module")
def mug_scene():
    from nodtamp.shapes import get_family
    from nodtamp.sim import PyBulletBackend

    b = PyBulletBackend()
    mug = get_family("mug").demo_instance()
    c, s = np.cos(1.3), np.sin(1.3)
    b.world.add_object(
        mug, make_pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), [0.5, 0.05, 0.0]), name="mug"
    )
    b.world.settle()
    yield b, mug
    b.close()


def test_rendered_table_backprojects_onto_its_plane(mug_scene):
    b, _ = mug_scene
    for cam in (
        CameraSpec.looking_at("a", [0.5, 0.9, 0.6], [0.5, 0.0, 0.0]),
        CameraSpec(
            "b",
            161,
            121,
            intrinsics_from_fov(161, 121, 45.0),
            look_at([0.5, 0.9, 0.6], [0.5, 0.0, 0.0], up=(1.0, 0.0, 0.0)),
        ),
    ):
        frame = render_pybullet(b.client, cam)
        pts = frame_points(frame, [b.world.table_id])
        pts = pts[pts[:, 2] > -0.05]  # the table's top, not its side faces
        assert len(pts) > 1000
        assert np.abs(pts[:, 2]).max() < 1e-4  # pixel centres and depth exactly right


def test_point_cloud_matches_mesh(mug_scene):
    b, mug = mug_scene
    obs = b.observe()
    clouds = segment_point_clouds(obs, 2000)
    cloud = clouds["mug"]
    assert (
        isinstance(cloud, PointCloud) and cloud.points.shape == (2000, 3) and cloud.points.dtype == np.float32
    )
    assert cloud.category == "mug"
    surface, _ = trimesh.sample.sample_surface(mug.mesh(), 40000, seed=0)
    surface = transform_points(b.world.get_pose("mug"), surface)
    chamfer = chamfer_distance(cloud.points, surface)
    assert chamfer <= 0.005, chamfer
    noisy = segment_point_clouds(obs, 2000, noise_sigma_m=0.004, rng=1)["mug"]
    assert chamfer_distance(noisy.points, surface) > chamfer


def test_segment_point_clouds_errors(mug_scene):
    b, _ = mug_scene
    obs = b.observe()
    with pytest.raises(UnknownNameError, match="'mug'"):
        segment_point_clouds(obs, 100, names=["cup"])
    with pytest.raises(InvalidInputError, match="n_points"):
        segment_point_clouds(obs, 0)
    blind = Observation(obs.frames[:1], {"ghost": (999,)}, obs.joint_positions, 0.08, obs.T_world_ee)
    with pytest.raises(ObjectNotVisibleError, match="ghost"):
        segment_point_clouds(blind, 100)
    assert segment_point_clouds(blind, 100, skip_missing=True) == {}


def test_voxel_downsample_and_fusion():
    pts = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [0.1, 0.0, 0.0]])
    out = voxel_downsample(pts, 0.01)
    assert len(out) == 2
    depth = np.ones((2, 2), np.float32)
    seg = np.array([[1, 2], [1, -1]])
    f = CameraFrame(np.zeros((2, 2, 3), np.uint8), depth, seg, np.eye(3), np.eye(4), "c")
    assert len(frame_points(f, [1])) == 2 and len(frame_points(f, [1, 2])) == 3


def test_perception_does_not_know_tasks_or_ground_truth():
    import ast
    import inspect

    import nodtamp.perception as perception

    tree = ast.parse(inspect.getsource(perception))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not any(m and (m.startswith("nodtamp.tasks") or m.startswith("nodtamp.shapes")) for m in imported)


def _yaw_pose(yaw_deg: float, t) -> np.ndarray:
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return make_pose(R, t)


def test_rigid_fit_recovers_a_yaw_and_rejects_unknown_families():
    rng = np.random.default_rng(0)
    A = rng.uniform(-0.1, 0.1, (50, 3))
    T = _yaw_pose(17.0, [0.01, -0.02, 0.005])
    B = transform_points(T, A)
    for dof in ("xyz_yaw", "se3"):
        np.testing.assert_allclose(rigid_fit(A, B, dof), T, atol=1e-9)
    with pytest.raises(UnknownNameError, match="xyz_yaw"):
        rigid_fit(A, B, "affine")


def _peg(length: float, radius: float = 0.007, n: int = 1500, seed: int = 0) -> np.ndarray:
    """Points on the upper half of a peg lying along +x from x = 0 to ``length`` (what a camera above
    sees), its end cap included."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, length, n)
    phi = rng.uniform(0.0, np.pi, n)
    side = np.column_stack([x, radius * np.cos(phi), radius * np.sin(phi)])
    r, a = radius * np.sqrt(rng.uniform(0, 1, 200)), rng.uniform(0.0, np.pi, 200)
    cap = np.column_stack([np.full(200, length), r * np.cos(a), r * np.abs(np.sin(a))])
    return np.concatenate([side, cap])


def test_register_local_slides_a_peg_end_onto_a_longer_pegs_end():
    """The demo's tip region of a 21 cm peg, placed 15 mm short of a 23.5 cm peg's tip and turned 5 deg,
    is registered so that its tip lands on the longer peg's tip (with and without the translation search)."""
    demo, new = _peg(0.21), _peg(0.235, seed=1)
    region_centre = np.array([0.17, 0.0, 0.0])
    T_off = _yaw_pose(5.0, [0.235 - 0.21 - 0.015, 0.002, 0.0])  # tip at 0.22: 15 mm short
    src = transform_points(T_off, demo)
    centre = T_off[:3, :3] @ region_centre + T_off[:3, 3]
    tip_demo = np.array([0.21, 0.0, 0.0])
    fit = register_local(src, new, centre, 0.07)
    assert fit is not None
    tip = transform_points(fit[0] @ T_off, tip_demo[None])[0]
    assert np.linalg.norm(tip - [0.235, 0.0, 0.0]) < 0.003, tip
    no_grid = register_local(src, new, centre, 0.07, grid_m=0.0)
    tip_icp = transform_points(no_grid[0] @ T_off, tip_demo[None])[0]
    assert np.linalg.norm(tip_icp - [0.235, 0.0, 0.0]) < 0.003, tip_icp
    # Nothing of the target near the region: no answer rather than a guess.
    assert register_local(src, new + [1.0, 0.0, 0.0], centre, 0.07) is None


def _standing_frame(seed: int, half: bool) -> np.ndarray:
    """An L of thin cylinders: a vertical peg 20 cm and a horizontal arm 10 cm along +x at its top; with
    ``half`` only the side facing -y (what one camera sees), else all round."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-np.pi, 0.0, 2000) if half else rng.uniform(-np.pi, np.pi, 2000)
    z = rng.uniform(0.0, 0.2, 1400)
    peg = np.c_[0.007 * np.cos(phi[:1400]), 0.007 * np.sin(phi[:1400]), z]
    x = rng.uniform(0.0, 0.1, 600)
    p2 = phi[1400:]
    arm = np.c_[x, 0.0055 * np.sin(p2), 0.2 + 0.0055 * np.cos(p2)]
    return np.concatenate([peg, arm])


def test_coarse_register_finds_the_basin_of_a_thin_part_seen_from_one_side():
    """A full L-shaped frame registered onto a half-seen copy (new samples) turned 130 deg and shifted
    3 cm: the coarse search's best start lies within a turn step of the truth, and local ICP from there
    puts the arm's tip within 6 mm."""
    full = _standing_frame(0, half=False)
    T_true = _yaw_pose(130.0, [0.6, -0.1, 0.03])
    seen = transform_points(T_true, _standing_frame(1, half=True))
    starts = coarse_register(full, seen)
    assert len(starts) == 3 and starts[0][0] <= starts[1][0] <= starts[2][0]
    cost, T = starts[0]
    turn = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    assert abs((turn - 130.0 + 180.0) % 360.0 - 180.0) <= 15.0
    fit = register_local(transform_points(T, full), seen, T[:3, 3] + T[:3, :3] @ full.mean(0), 0.3)
    assert fit is not None
    T_fit = fit[0] @ T
    tip = np.array([0.1, 0.0, 0.2])
    assert np.linalg.norm(transform_points(T_fit, tip[None])[0] - transform_points(T_true, tip[None])[0]) < 0.006
    with pytest.raises(InvalidInputError):
        coarse_register(full[:2], seen)
