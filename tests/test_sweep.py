"""Set-points tracked by IK and what the arm sweeps into (real Panda kinematics and planning scene)."""

from __future__ import annotations

import numpy as np

from nodtamp.geometry import axis_angle_to_matrix, make_pose
from nodtamp.perception import PointCloud
from nodtamp.planning.motion import PlanningScene
from nodtamp.planning.pre_pose import line, retreat
from nodtamp.planning.sweep import (
    SWEEP_MESSAGE,
    arm_hits_table,
    ends_in,
    follow_ik,
    ik_or_none,
    retreat_clear_of_table,
    same_set_points,
    sweep_collisions,
    sweep_message,
)
from nodtamp.sim import HOME_JOINTS
from nodtamp.sim.kinematics import PandaKinematics


def test_set_point_sweep_names_the_neighbour_in_the_way_and_leaves_out_the_target():
    """The TCP moved 20 cm sideways through a box seen as a cloud: the swept joint path (tracked by IK, as
    the controller will) hits it; with the box as the skill's target (ignored), or moved away, it is free."""
    kin = PandaKinematics()
    T0 = kin.fk(HOME_JOINTS)
    T1 = T0.copy()
    T1[1, 3] += 0.2
    path: list = []
    assert follow_ik(kin, HOME_JOINTS, line(T0, T1), path) is not None and len(path) >= 10
    rng = np.random.default_rng(0)
    mid = (T0[:3, 3] + T1[:3, 3]) / 2
    box = (mid + rng.uniform(-0.03, 0.03, (2000, 3))).astype(np.float32)
    far = box + np.float32([0.0, 0.0, 0.4])
    with PlanningScene([PointCloud("box", "bin", box)]) as scene:
        hits = sweep_collisions(scene, path, ("table",))
        assert hits and all(h.b == "box" for h in hits)
        assert sweep_message(hits).startswith(SWEEP_MESSAGE) and "box" in sweep_message(hits)
        assert sweep_collisions(scene, path, ("box", "table")) == ()
    with PlanningScene([PointCloud("box", "bin", far)]) as scene:
        assert sweep_collisions(scene, path, ("table",)) == ()


def test_ik_or_none():
    kin = PandaKinematics()
    T = kin.fk(HOME_JOINTS)
    q = ik_or_none(kin, T, HOME_JOINTS, seed=0)
    assert q is not None and np.allclose(kin.fk(q)[:3, 3], T[:3, 3], atol=1e-3)
    T_far = T.copy()
    T_far[:3, 3] = [3.0, 0.0, 0.5]  # 3 m away: out of the arm's reach
    assert ik_or_none(kin, T_far, HOME_JOINTS, seed=0) is None


def test_same_set_points_within_a_few_millimetres_and_degrees():
    kin = PandaKinematics()
    T = np.stack([kin.fk(HOME_JOINTS)] * 3)
    near = T.copy()
    near[:, 0, 3] += 0.002
    far = T.copy()
    far[1, 0, 3] += 0.01
    turned = T.copy()
    c, s = np.cos(0.1), np.sin(0.1)  # 5.7 deg about x
    turned[2, :3, :3] = turned[2, :3, :3] @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    assert same_set_points(T, near)
    assert not same_set_points(T, far) and not same_set_points(T, turned) and not same_set_points(T, T[:2])


def test_a_retreat_that_would_end_in_the_table_stops_short_of_it():
    """A release 14 cm above the table with the approach axis 20 deg above the horizontal: backing off the
    full 10 cm drives the empty hand into the table (the next motion could not start there). The retreat
    is shortened until it ends clear; a top-down release's retreat (up) is kept as it is."""
    kin = PandaKinematics()
    R_forward = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # approach axis along world +x
    T = make_pose(axis_angle_to_matrix(np.array([0.0, -np.radians(20.0), 0.0])) @ R_forward, [0.55, 0.0, 0.14])
    q = kin.ik(T, HOME_JOINTS).q
    back: list = []
    assert follow_ik(kin, q, line(T, retreat(T, 0.10)), back) is not None
    with PlanningScene([]) as scene:
        assert not ends_in(scene, [q], "table") and ends_in(scene, back, "table")
        q_end, path, end, hits = retreat_clear_of_table(kin, scene, q, T, back, 0.10)
        assert q_end is not None and end is not None and hits == ()
        assert 0.0 < np.linalg.norm(end[:3, 3] - T[:3, 3]) < 0.10 - 1e-6
        assert not ends_in(scene, path, "table") and np.allclose(path[-1], q_end)
        T_down = kin.fk(HOME_JOINTS)  # the TCP pointing down above the table
        down: list = []
        q_up = follow_ik(kin, HOME_JOINTS, line(T_down, retreat(T_down, 0.10)), down)
        q_e, path_e, end_e, hits_e = retreat_clear_of_table(kin, scene, HOME_JOINTS, T_down, down, 0.10)
        assert end_e is None and hits_e == () and path_e is down and np.allclose(q_e, q_up)


def test_the_arm_alone_against_the_table():
    """A top-down hand lowered from 30 cm to 3 cm below the table top: its fingers end in the table, which
    arm_hits_table finds; a box seen beside the path is left out, and the path stopped at 15 cm is free."""
    kin = PandaKinematics()
    down = np.diag([1.0, -1.0, -1.0])
    T_high, T_low, T_mid = (make_pose(down, [0.5, 0.0, z]) for z in (0.30, -0.03, 0.15))
    q = kin.ik(T_high, HOME_JOINTS).q
    low: list = []
    mid: list = []
    assert follow_ik(kin, q, line(T_high, T_low), low) is not None
    assert follow_ik(kin, q, line(T_high, T_mid), mid) is not None
    box = (np.array([0.5, 0.0, 0.2]) + np.random.default_rng(0).uniform(-0.03, 0.03, (500, 3))).astype(np.float32)
    with PlanningScene([PointCloud("box", "bin", box)]) as scene:
        assert sweep_collisions(scene, mid, ("table",))  # the box is in the way of the whole hand
        assert arm_hits_table(scene, low)
        assert not arm_hits_table(scene, mid)
