"""Obstacles from point clouds (nodtamp.planning.motion.obstacles): voxel boxes and their PyBullet bodies."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.planning.motion.obstacles import (
    _TABLE_CLEARANCE_M,
    DEFAULT_VOXEL_M,
    TABLE_TOP_Z,
    ObstacleModel,
    _load_box_body,
    voxel_boxes,
)


def test_voxel_boxes_cover_points_and_keep_an_open_box_open():
    rng = np.random.default_rng(0)
    # An open-topped 20 x 16 x 10 cm box: floor and four walls, sampled sparsely (pinholes).
    lo, hi = np.array([0.3, -0.08, 0.0]), np.array([0.5, 0.08, 0.1])
    faces = []
    for axis in (0, 1):
        for side in (lo, hi):
            pts = rng.uniform(lo + [0, 0, 0.002], hi, (1500, 3))  # above the table-top clipping
            pts[:, axis] = side[axis]
            faces.append(pts)
    floor = rng.uniform(lo, hi, (1500, 3))
    floor[:, 2] = 0.004
    pts = np.concatenate(faces + [floor])
    lower, upper, n_vox = voxel_boxes(pts, 0.01)
    model = ObstacleModel("box", "bin", lower, upper, 0.01, n_vox, len(pts))
    assert model.contains(pts).all()
    assert model.n_boxes <= 40 < n_vox
    # Disjoint boxes: their volumes add up to the occupied volume.
    np.testing.assert_allclose(np.prod(upper - lower, axis=1).sum(), n_vox * 1e-6, rtol=0.05)
    inside = rng.uniform(lo + 0.025, hi - [0.025, 0.025, 0.0], (2000, 3))
    inside[:, 2] = rng.uniform(0.025, 0.1, 2000)
    assert not model.contains(inside).any()
    # Pinholes in a wall get closed: a dense probe grid on the wall plane is covered.
    yy, zz = np.meshgrid(np.linspace(-0.07, 0.07, 30), np.linspace(0.01, 0.09, 20))
    probe = np.stack([np.full(yy.size, 0.3), yy.ravel(), zz.ravel()], axis=1)
    assert model.contains(probe).all()
    with pytest.raises(InvalidInputError, match="voxel_size_m"):
        voxel_boxes(pts, 0.0)
    with pytest.raises(InvalidInputError, match="shape"):
        voxel_boxes(pts[:, :2])


def test_boxes_start_above_the_table_and_load_as_one_body():
    rng = np.random.default_rng(1)
    pts = rng.uniform([0.3, -0.05, -0.02], [0.4, 0.05, 0.08], (3000, 3))  # partly below the table top
    lower, upper, n_vox = voxel_boxes(pts, DEFAULT_VOXEL_M, inflate_m=0.005)
    assert lower[:, 2].min() == pytest.approx(TABLE_TOP_Z + _TABLE_CLEARANCE_M)
    assert np.all(upper[:, 2] > lower[:, 2])
    unclipped, _, _ = voxel_boxes(pts, DEFAULT_VOXEL_M, inflate_m=0.005, min_z=None)
    assert unclipped[:, 2].min() < TABLE_TOP_Z
    with pytest.raises(InvalidInputError, match="inflate_m"):
        voxel_boxes(pts, inflate_m=0.5)
    # More than PyBullet's 16-shape limit of createCollisionShapeArray: every box is loaded.
    grid = np.stack(np.meshgrid(*[np.arange(4) * 0.04] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    lower, upper, n_vox = voxel_boxes(grid + [0.305, 0.005, 0.015], DEFAULT_VOXEL_M)
    assert len(lower) == n_vox == 64
    client = p.connect(p.DIRECT)
    try:
        body = _load_box_body(client, lower, upper, visual=False)
        assert len(p.getCollisionShapeData(body, -1, physicsClientId=client)) == len(lower)
        lo, hi = p.getAABB(body, -1, physicsClientId=client)
        np.testing.assert_allclose(lo, lower.min(axis=0), atol=0.002)
        np.testing.assert_allclose(hi, upper.max(axis=0), atol=0.002)
    finally:
        p.disconnect(physicsClientId=client)
