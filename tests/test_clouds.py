"""Perception clouds: camera conventions, back-projection, fusion, noise, downsampling, visibility."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nodtamp.backend import CameraFrame, Observation
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import make_pose, rot_z, transform_points
from nodtamp.perception.clouds import (
    ObjectNotVisibleError,
    PointCloud,
    backproject,
    frame_points,
    intrinsics_from_fov,
    look_at,
    segment_point_clouds,
    voxel_downsample,
)
from nodtamp.perception.registration import chamfer_distance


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
    # The same seed gives the same cloud.
    again = segment_point_clouds(obs, 2000, noise_sigma_m=0.004, rng=1)["mug"]
    np.testing.assert_array_equal(again.points, noisy.points)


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


def _sliver_observation(n_pixels: int = 40) -> Observation:
    """One 64 x 64 camera at the origin looking along +z whose object ``sliver`` covers ``n_pixels``
    pixels of one row at 1 m: with a 10000 px focal length they lie 0.1 mm apart (x from 0.05 mm on),
    40 of them in two 3 mm voxels."""
    depth = np.full((64, 64), np.inf, np.float32)
    seg = np.full((64, 64), -1, np.int32)
    depth[32, :n_pixels] = 1.0
    seg[32, :n_pixels] = 7
    K = np.array([[10000.0, 0.0, -0.5], [0.0, 10000.0, 31.5], [0.0, 0.0, 1.0]])
    frame = CameraFrame(np.zeros((64, 64, 3), np.uint8), depth, seg, K, np.eye(4), "c")
    return Observation((frame,), {"sliver": (7,)}, np.zeros(7), 0.08, np.eye(4), {"sliver": "mug"})


def test_min_points_counts_distinct_observed_points_not_the_drawn_ones():
    """40 pixels that fall into 2 voxels are 2 distinct points: not enough for ``min_points`` = 30 (the
    draw of ``n_points`` would repeat them 1000 times each)."""
    obs = _sliver_observation(40)
    with pytest.raises(ObjectNotVisibleError, match=r"2 distinct points \(from 40 pixels\)") as e:
        segment_point_clouds(obs, 2000)
    assert e.value.object_name == "sliver" and e.value.n_points == 2 and e.value.n_pixels == 40
    assert segment_point_clouds(obs, 2000, skip_missing=True) == {}
    # Without downsampling the 40 pixels are 40 distinct points: enough.
    cloud = segment_point_clouds(obs, 2000, voxel_size=0.0)["sliver"]
    assert cloud.points.shape == (2000, 3) and len(np.unique(cloud.points, axis=0)) == 40
    assert segment_point_clouds(obs, 100, min_points=2)["sliver"].points.shape == (100, 3)


def test_voxel_downsample_and_fusion():
    pts = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [0.1, 0.0, 0.0]])
    out = voxel_downsample(pts, 0.01)
    assert len(out) == 2
    depth = np.ones((2, 2), np.float32)
    seg = np.array([[1, 2], [1, -1]])
    f = CameraFrame(np.zeros((2, 2, 3), np.uint8), depth, seg, np.eye(3), np.eye(4), "c")
    assert len(frame_points(f, [1])) == 2 and len(frame_points(f, [1, 2])) == 3


def test_a_cloud_moved_rigidly_keeps_its_name_and_shape():
    c = PointCloud("mug_0", "mug", np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32))
    T = make_pose(rot_z(0.5), np.array([0.1, -0.2, 0.03]))
    m = c.moved(T)
    assert (m.name, m.category, m.points.dtype) == ("mug_0", "mug", np.float32)
    np.testing.assert_allclose(m.points, c.points @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(m.points - m.centroid, axis=1),
                               np.linalg.norm(c.points - c.centroid, axis=1), atol=1e-5)
