"""nodtamp.sim.kinematics: the IK's rotation error and its rule for dropping stalled starts."""

from __future__ import annotations

import numpy as np

from nodtamp.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from nodtamp.sim import kinematics
from nodtamp.sim.kinematics import PandaKinematics


def test_rotation_error_matches_the_quaternion_route_up_to_a_half_turn():
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(3000, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    edges = [0.0, 1e-9, 1e-7, 2.99, 3.0, 3.01, 3.1, 3.14, np.pi - 1e-9, np.pi]
    angles = np.concatenate([rng.uniform(0, np.pi, 2990), edges])
    R = axis_angle_to_matrix(axes * angles[:, None])
    err = kinematics._rotation_error(R)
    ref = matrix_to_axis_angle(R)
    # A half turn about a and about -a are the same rotation: compare the rotations there.
    np.testing.assert_allclose(axis_angle_to_matrix(err), R, atol=1e-9)
    near = angles < 3.1
    np.testing.assert_allclose(err[near], ref[near], atol=1e-9)


def test_dropping_stalled_starts_keeps_every_reachable_target(monkeypatch):
    kin = PandaKinematics()
    rng = np.random.default_rng(3)
    q_true = rng.uniform(kin.lower, kin.upper, size=(25, 7))
    targets = kin.fk(q_true)
    far = targets[:5].copy()
    far[:, :3, 3] *= 1.7  # mostly out of reach
    poses = np.concatenate([targets, far])
    with_rule = [kin.ik(T).success for T in poses]
    monkeypatch.setattr(kinematics, "_STALL_WINDOW", 10**6)
    without_rule = [kin.ik(T).success for T in poses]
    assert with_rule == without_rule
    assert all(with_rule[:25])
