"""Property tests for the numpy SE(3) toolkit: group axioms, round trips, conventions."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nodtamp import geometry as g
from nodtamp.errors import InvalidInputError

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)
vec3 = arrays(np.float64, (3,), elements=st.floats(-2.0, 2.0, allow_nan=False))
rotvecs = arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0, allow_nan=False)).filter(
    lambda v: np.linalg.norm(v) < np.pi - 1e-3
)


@st.composite
def poses(draw):
    return g.pose_from_pos_quat_xyzw(draw(vec3), draw(quats))


def assert_same_rotation(q1, q2, atol=1e-6):
    """q and -q are the same rotation; compare up to sign."""
    assert g.quat_xyzw_close(q1, q2, atol=atol), (q1, q2)


@given(quats)
def test_quat_matrix_round_trip(q):
    R = g.quat_xyzw_to_matrix(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert_same_rotation(g.matrix_to_quat_xyzw(R), q / np.linalg.norm(q))


def test_quat_sign_helper_distinguishes_different_rotations():
    q = np.array([0.0, 0.0, 0.0, 1.0])
    assert g.quat_xyzw_close(q, -q)
    assert not g.quat_xyzw_close(q, np.array([1.0, 0.0, 0.0, 0.0]))


def test_xyzw_order_matches_pybullet_convention():
    # 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45); maps x-axis to y-axis.
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    assert np.allclose(g.quat_xyzw_to_matrix(q) @ [1, 0, 0], [0, 1, 0])


@given(poses(), poses(), poses())
def test_composition_is_associative(A, B, C):
    assert np.allclose(g.compose(g.compose(A, B), C), g.compose(A, g.compose(B, C)), atol=1e-9)


@given(poses())
def test_inverse_and_identity(T):
    assert np.allclose(g.compose(T, g.invert_pose(T)), np.eye(4), atol=1e-9)
    assert np.allclose(g.compose(g.invert_pose(T), T), np.eye(4), atol=1e-9)
    assert np.allclose(g.compose(T, np.eye(4)), T)


@given(poses(), poses(), arrays(np.float64, (5, 3), elements=st.floats(-1, 1)))
def test_transform_points_is_a_group_action(A, B, P):
    assert np.allclose(g.transform_points(g.compose(A, B), P), g.transform_points(A, g.transform_points(B, P)))
    # rigid: distances preserved
    d0 = np.linalg.norm(P[:, None] - P[None], axis=-1)
    Q = g.transform_points(A, P)
    assert np.allclose(np.linalg.norm(Q[:, None] - Q[None], axis=-1), d0, atol=1e-9)


@given(poses())
def test_pos_quat_round_trip(T):
    p, q = g.pos_quat_xyzw_from_pose(T)
    assert np.allclose(g.pose_from_pos_quat_xyzw(p, q), T, atol=1e-9)


@given(rotvecs)
def test_axis_angle_round_trip(v):
    R = g.axis_angle_to_matrix(v)
    assert np.allclose(g.matrix_to_axis_angle(R), v, atol=1e-6)
    assert np.isclose(g.rotation_angle(R), np.linalg.norm(v), atol=1e-6)


def test_matrix_to_quat_handles_half_turns():
    for axis in np.eye(3):
        R = g.axis_angle_to_matrix(axis * np.pi)
        assert np.allclose(g.quat_xyzw_to_matrix(g.matrix_to_quat_xyzw(R)), R, atol=1e-9)


@given(poses(), poses())
def test_interpolation_end_points_and_midpoint(A, B):
    assert np.allclose(g.interpolate_poses(A, B, 0.0), A, atol=1e-7)
    assert np.allclose(g.interpolate_poses(A, B, 1.0), B, atol=1e-7)
    M = g.interpolate_poses(A, B, 0.5)
    _, ang_am = g.pose_distance(A, M)
    _, ang_mb = g.pose_distance(M, B)
    assert np.isclose(ang_am, ang_mb, atol=1e-6)  # slerp is constant speed
    assert np.allclose(M[:3, 3], (A[:3, 3] + B[:3, 3]) / 2)


def test_batched_numpy_functions():
    rng = np.random.default_rng(0)
    T = g.random_pose(rng, size=7)
    assert T.shape == (7, 4, 4)
    p, q = g.pos_quat_xyzw_from_pose(T)
    assert p.shape == (7, 3) and q.shape == (7, 4)
    assert np.allclose(g.compose(T, g.invert_pose(T)), np.eye(4), atol=1e-9)
    P = rng.normal(size=(7, 10, 3))
    Q = g.transform_points(T, P)
    assert np.allclose(Q[3], g.transform_points(T[3], P[3]))
    path = g.interpolate_poses(T[0], T[1], np.linspace(0, 1, 5))
    assert path.shape == (5, 4, 4)


def test_pose_record():
    rng = np.random.default_rng(4)
    T_world_ee = g.Pose(g.random_pose(rng))
    T_ee_obj = g.Pose.from_pos_quat_xyzw([0, 0, 0.1], [0, 0, 0, 1])
    T_world_obj = T_world_ee @ T_ee_obj
    assert np.allclose((T_world_obj @ T_world_obj.inverse()).matrix, np.eye(4))
    assert np.allclose(T_world_obj.apply(np.zeros((1, 3)))[0], T_world_ee.apply([[0, 0, 0.1]])[0])
    with pytest.raises(ValueError):
        T_world_ee.matrix[0, 0] = 5.0  # frozen: the matrix is read-only


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(InvalidInputError, match="quat_xyzw"):
        g.quat_xyzw_to_matrix(np.zeros(4))
    with pytest.raises(InvalidInputError, match="shape"):
        g.quat_xyzw_to_matrix(np.ones(3))
    with pytest.raises(InvalidInputError, match="finite"):
        g.pos_quat_xyzw_from_pose(np.full((4, 4), np.nan))
    with pytest.raises(InvalidInputError, match="rotation"):
        g.Pose(np.diag([1.0, 1.0, -1.0, 1.0]))


@given(poses(), st.floats(-0.5, 0.5))
def test_lifted_and_backed_off(T, d):
    L = g.lifted(T, d)
    assert np.allclose(L[:3, :3], T[:3, :3]) and np.allclose(L[:3, 3] - T[:3, 3], [0, 0, d])
    B = g.backed_off(T, d)
    assert np.allclose(B, g.compose(T, g.make_pose(t=np.array([0.0, 0.0, -d]))))


@given(st.floats(-10.0, 10.0, allow_nan=False))
@settings(max_examples=50, deadline=None)
def test_rot_z_is_the_rotation_about_z(yaw):
    R = g.rot_z(yaw)
    assert R.shape == (3, 3) and np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    assert np.allclose(R @ [1.0, 0.0, 0.0], [np.cos(yaw), np.sin(yaw), 0.0])
    assert np.allclose(R, g.axis_angle_to_matrix(np.array([0.0, 0.0, yaw])))


def test_numpy_geometry_does_not_load_torch():
    """numpy-only callers (simulation, tasks) import nodtamp.geometry without paying for torch."""
    code = "import sys, nodtamp.geometry; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
