"""PyBullet rendering of a pinhole camera: OpenGL view and projection matrices, metric depth.

OpenGL conversion (for PyBullet's renderer): the OpenGL camera looks along its -z with y up, i.e.
``T_cv_gl = diag(1, -1, -1)``; the projection matrix built from K (:func:`opengl_projection_matrix`)
maps pixel centres exactly as PyBullet's TinyRenderer samples them, and depth-buffer values b in [0, 1]
become metric depth ``d = far near / (far - (far - near) b)`` (:func:`depth_buffer_to_metric`).
:func:`render_pybullet` needs only a PyBullet client id and a ``nodtamp.perception.CameraSpec``; the
frames it returns are back-projected by ``nodtamp.perception``.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from nodtamp.backend import CameraFrame, check_pose_array
from nodtamp.geometry import invert_pose
from nodtamp.perception import CameraSpec

__all__ = ["depth_buffer_to_metric", "opengl_projection_matrix", "opengl_view_matrix", "render_pybullet"]

_T_CV_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def opengl_view_matrix(T_world_camera: np.ndarray) -> np.ndarray:
    """(4, 4) OpenGL view matrix (world -> OpenGL eye coordinates) of an OpenCV-convention camera pose.
    PyBullet expects it flattened column-major: ``M.T.ravel()``."""
    return invert_pose(check_pose_array("T_world_camera", T_world_camera) @ _T_CV_GL)


def opengl_projection_matrix(K: np.ndarray, width: int, height: int, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL projection matrix that makes PyBullet's TinyRenderer reproduce pinhole ``K`` exactly
    (integer pixel centres, row 0 at the top as PyBullet returns images). Flatten column-major for PyBullet.

    TinyRenderer samples pixels at integer screen coordinates, ``x_s = (x_ndc + 1) W / 2`` and
    ``y_s = (y_ndc + 1) H / 2``, and returns row ``v = H - 1 - y_s``; so column u is at
    ``x_ndc = 2 u / W - 1`` and row v at ``y_ndc = 1 - 2 (v + 1) / H`` (``tests/test_render.py``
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
