"""PyBullet rendering: OpenGL matrices reproduce the pinhole camera, metric depth from the depth buffer."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.perception import CameraSpec, frame_points, intrinsics_from_fov, look_at
from nodtamp.sim.render import depth_buffer_to_metric, render_pybullet


def test_depth_buffer_to_metric():
    near, far = 0.1, 2.0
    z = np.array([0.1, 0.5, 1.9])
    b = (far / (far - near)) * (1 - near / z)  # OpenGL depth buffer in [0, 1]
    np.testing.assert_allclose(depth_buffer_to_metric(b, near, far), z, rtol=1e-5)
    assert np.isinf(depth_buffer_to_metric(np.array([1.0]), near, far)[0])


@pytest.fixture(scope="module")
def table():
    from nodtamp.sim import PyBulletBackend

    b = PyBulletBackend()
    yield b
    b.close()


def test_rendered_table_backprojects_onto_its_plane(table):
    b = table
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
