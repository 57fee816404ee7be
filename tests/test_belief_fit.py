"""The believed cloud of an object checked against the one seen: a frame that settled tilted in its stand."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.geometry import axis_angle_to_matrix
from nodtamp.perception.belief_fit import CHAMFER_CAP_M, FACING_MIN_COS, MIN_GAIN, covisible, register_belief
from nodtamp.perception.registration import chamfer_distance

# A standing frame (metres, object frame, base at the origin): a post and the arm at its top.
BOXES = [((-0.01, -0.01, 0.0), (0.01, 0.01, 0.25)), ((-0.01, -0.01, 0.23), (0.15, 0.01, 0.25))]


def frame_surface(rng: np.random.Generator, n: int, seen_from_front: bool = False) -> np.ndarray:
    """(n, 3) points drawn uniformly per face of the boxes; ``seen_from_front``: only the faces a camera
    in front (-y) and above sees (no back face, no underside)."""
    pts = []
    for lo, hi in BOXES:
        lo, hi = np.array(lo), np.array(hi)
        for axis in range(3):
            for side in (0, 1):
                if seen_from_front and (axis, side) in ((1, 1), (2, 0)):
                    continue
                p = lo + rng.random((n // 12, 3)) * (hi - lo)
                p[:, axis] = (lo if side == 0 else hi)[axis]
                pts.append(p)
    return np.concatenate(pts)


def tilt_about_base(deg: float, axis: tuple[float, float, float]) -> np.ndarray:
    """(4, 4): a turn of ``deg`` about ``axis`` through the frame's base (the origin)."""
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.radians(deg) * np.asarray(axis, dtype=float))
    return T


@pytest.fixture
def believed():
    rng = np.random.default_rng(5)
    return rng, frame_surface(rng, 2400)


def test_a_frame_settled_a_few_degrees_off_is_found(believed):
    rng, pts = believed
    T_true = tilt_about_base(4.0, (1.0, 0.0, 0.0))  # the arm's tip moves ~18 mm
    seen = frame_surface(rng, 2400, seen_from_front=True) @ T_true[:3, :3].T + T_true[:3, 3]
    fit, corrected = register_belief(pts, seen)
    truth = pts @ T_true[:3, :3].T + T_true[:3, 3]
    assert fit.believed and fit.chamfer_after_m <= (1 - MIN_GAIN) * fit.chamfer_before_m
    assert abs(fit.shift_max_m - np.linalg.norm(truth - pts, axis=1).max()) < 0.0015
    assert np.linalg.norm(corrected - truth, axis=1).max() < 0.0015
    assert np.allclose(fit.T_correction @ np.r_[pts[0], 1.0], np.r_[corrected[0], 1.0])


def test_a_frame_where_the_plan_left_it_moves_less_than_a_millimetre(believed):
    rng, pts = believed
    seen = frame_surface(rng, 2400, seen_from_front=True)
    fit, corrected = register_belief(pts, seen)
    assert fit.shift_max_m < 0.001
    assert np.linalg.norm(corrected - pts, axis=1).max() < 0.001
    assert chamfer_distance(pts, seen, CHAMFER_CAP_M) == pytest.approx(fit.chamfer_before_m)


def test_bad_input_names_what_is_wrong(believed):
    _, pts = believed
    with pytest.raises(InvalidInputError, match="believed cloud of frame"):
        register_belief(np.zeros((0, 3)), pts, "believed cloud of frame")
    with pytest.raises(InvalidInputError, match="cloud seen now"):
        register_belief(pts, np.full((10, 3), np.nan))


def tube_surface(rng, n, p0, p1, radius):
    """(n, 3) points and outward normals on the side of a tube from ``p0`` to ``p1`` (object frame)."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    a, s = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 1, n)
    normals = np.cos(a)[:, None] * u + np.sin(a)[:, None] * v
    return p0 + s[:, None] * (p1 - p0) + radius * normals, normals


def seen_from(rng, T_world_obj, cameras):
    """A fresh draw of an L of tubes (a peg and the arm at its top) at ``T_world_obj``, the points whose
    outward normal faces one of the ``cameras`` (C, 3)."""
    parts = [tube_surface(rng, 6000, (0, 0, 0), (0, 0, 0.22), 0.010),
             tube_surface(rng, 4000, (0, 0, 0.21), (0.12, 0, 0.21), 0.006)]
    pts = np.concatenate([p for p, _ in parts]) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    nrm = np.concatenate([n for _, n in parts]) @ T_world_obj[:3, :3].T
    rays = cameras[None] - pts[:, None]
    facing = np.einsum("nj,ncj->nc", nrm, rays / np.linalg.norm(rays, axis=-1, keepdims=True)).max(1) > 0.05
    return pts[facing]


def test_the_covisible_part_is_what_both_camera_sets_face():
    """A tube lying along x seen from straight above holds its top half; moved by nothing and tested
    against one camera far along +y, only the points facing +y of that half are kept -- and the other way
    round, a cloud seen from +y keeps what faces up (within the facing angle)."""
    rng = np.random.default_rng(7)
    pts, normals = tube_surface(rng, 8000, (0.4, 0.0, 0.02), (0.6, 0.0, 0.02), 0.02)
    above, side = np.array([[0.5, 0.0, 2.0]]), np.array([[0.5, 2.0, 0.02]])
    top = pts[normals[:, 2] > 0.05]
    keep = covisible(top, above, side)
    ny = (top[:, 1] - 0.0) / 0.02  # the outward normal's y on the tube
    c = FACING_MIN_COS  # the far camera's rays are nearly +y: a point's cosine is its normal's y
    assert keep[ny > c + 0.1].mean() > 0.9 and keep[ny < c - 0.1].mean() < 0.05
    front = pts[normals[:, 1] > 0.05]
    keep = covisible(front, side, above)
    nz = (front[:, 2] - 0.02) / 0.02
    assert keep[nz > c + 0.1].mean() > 0.9 and keep[nz < c - 0.1].mean() < 0.05


def test_a_standing_part_seen_from_the_side_is_registered_on_what_both_views_hold():
    """Believed from a view lying flat, seen standing: the fit with the cameras finds the tilt."""
    rng = np.random.default_rng(7)
    cameras = np.array([(0.45, -0.5, 0.6), (0.45, 0.5, 0.6), (1.3, -0.3, 0.3)])
    lying = np.eye(4)
    lying[:3, :3] = axis_angle_to_matrix(np.array([0.0, np.pi / 2, 0.0]))  # the peg along +x, on the table
    lying[:3, 3] = (0.45, 0.0, 0.01)
    standing = np.eye(4)
    standing[:3, 3] = (0.6, 0.1, 0.05)
    M = standing @ np.linalg.inv(lying)  # how the plan moved it
    believed = seen_from(rng, lying, cameras) @ M[:3, :3].T + M[:3, 3]
    D = tilt_about_base(3.0, (1.0, 0.0, 0.0))
    D[:3, 3] = (0.6, 0.1, 0.05) - D[:3, :3] @ (0.6, 0.1, 0.05) + (0.002, -0.002, 0.0)  # about its base
    seen = seen_from(rng, D @ standing, cameras)
    truth = believed @ D[:3, :3].T + D[:3, 3]
    fit, part = register_belief(believed, seen, T_then_now=M, cameras=cameras)
    before = np.median(np.linalg.norm(believed - truth, axis=1))
    err = np.median(np.linalg.norm(part - truth, axis=1))
    assert fit.believed and fit.shift_max_m > 0.005 and err < 0.25 * before, (err, before)
