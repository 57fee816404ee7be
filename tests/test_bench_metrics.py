"""Scores shared by the benches: grasp errors up to the gripper's half turn, axis tilts, surface clouds."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.bench.metrics import axis_tilt_deg, grasp_error, surface_cloud
from nodtamp.geometry import axis_angle_to_matrix, make_pose
from nodtamp.shapes import get_family


def test_grasp_error_is_taken_up_to_the_half_turn_about_the_approach_axis():
    T = make_pose(axis_angle_to_matrix(np.array([0.2, -0.1, 0.4])), np.array([0.1, 0.0, 0.2]))
    flipped = T @ make_pose(np.diag([-1.0, -1.0, 1.0]))
    assert grasp_error(flipped, T) == pytest.approx((0.0, 0.0), abs=1e-5)
    mm, deg = grasp_error(flipped, T, symmetric=False)
    assert mm == pytest.approx(0.0, abs=1e-9) and deg == pytest.approx(180.0, abs=1e-3)
    moved = T.copy()
    moved[:3, 3] += (0.003, 0.0, -0.004)
    assert grasp_error(moved, T)[0] == pytest.approx(5.0)


def test_axis_tilt_ignores_turns_about_the_axis():
    T = np.eye(4)
    about_z = make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, 1.3])), np.zeros(3))
    tilted = make_pose(axis_angle_to_matrix(np.array([np.radians(10.0), 0.0, 0.0])), np.zeros(3))
    assert axis_tilt_deg(about_z, T) == pytest.approx(0.0, abs=1e-6)
    assert axis_tilt_deg(tilted, T) == pytest.approx(10.0)


def test_surface_cloud_is_in_the_world_frame():
    mug = get_family("mug").demo_instance()
    T = make_pose(np.eye(3), np.array([1.0, 2.0, 3.0]))
    P = surface_cloud(mug, T, 256, np.random.default_rng(0))
    lo, hi = mug.mesh().bounds
    assert P.shape == (256, 3)
    assert np.all(P >= lo + T[:3, 3] - 1e-9) and np.all(P <= hi + T[:3, 3] + 1e-9)
