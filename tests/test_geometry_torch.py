"""Tests of the batched torch SE(3) helpers: agreement with the numpy toolkit, gradients, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nodtamp import geometry as g
from nodtamp import geometry_torch as gt
from nodtamp.errors import UnknownNameError

rotvecs = arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0, allow_nan=False)).filter(
    lambda v: np.linalg.norm(v) < np.pi - 1e-3
)


@settings(max_examples=30)
@given(rotvecs)
def test_torch_axis_angle_matches_numpy(v):
    Rt = gt.axis_angle_to_matrix_torch(torch.tensor(v)).numpy()
    assert np.allclose(Rt, g.axis_angle_to_matrix(v), atol=1e-9)


def test_torch_axis_angle_gradient_finite_at_zero():
    v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    gt.axis_angle_to_matrix_torch(v).sum().backward()
    assert torch.isfinite(v.grad).all()


def test_rot6d_round_trip_and_orthonormal():
    rng = np.random.default_rng(1)
    R = torch.tensor(g.random_rotation(rng, 16))
    assert torch.allclose(gt.rot6d_to_matrix_torch(gt.matrix_to_rot6d_torch(R)), R, atol=1e-9)
    R2 = gt.rot6d_to_matrix_torch(torch.randn(16, 6, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(16, 3, 3)
    assert torch.allclose(R2 @ R2.transpose(-1, -2), eye, atol=1e-9)
    assert torch.allclose(torch.linalg.det(R2), torch.ones(16, dtype=torch.float64))


def test_gradient_descent_recovers_a_rotation():
    """The parametrisations are usable by gradient descent: fit R so that R P = Q."""
    rng = np.random.default_rng(2)
    P = torch.tensor(rng.normal(size=(50, 3)))
    R_true = torch.tensor(g.random_rotation(rng))
    Q = P @ R_true.T
    for param, init in (("axis_angle", torch.full((3,), 0.1)), ("6d", torch.tensor([1.0, 0, 0, 0, 1, 0]))):
        rot = init.clone().double().requires_grad_(True)
        t = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        opt = torch.optim.Adam([rot, t], lr=0.05)
        for _ in range(600):
            T = gt.pose_from_params_torch(t, rot, param)
            loss = ((gt.transform_points_torch(T, P) - Q) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        assert loss.item() < 1e-5, param


def test_torch_pose_helpers_match_numpy():
    rng = np.random.default_rng(3)
    T = g.random_pose(rng, size=4)
    Tt = torch.tensor(T)
    assert np.allclose(gt.invert_pose_torch(Tt).numpy(), g.invert_pose(T))
    P = rng.normal(size=(4, 6, 3))
    assert np.allclose(gt.transform_points_torch(Tt, torch.tensor(P)).numpy(), g.transform_points(T, P))


def test_bad_parametrisation_raises_a_clear_error():
    with pytest.raises(UnknownNameError, match="axis_angle"):
        gt.pose_from_params_torch(torch.zeros(3), torch.zeros(4), "quaternion")
