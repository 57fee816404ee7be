"""The planning scene (nodtamp.planning.motion.scene and its base collision_scene): collision checks and
motion queries in a scene built from perceived clouds (real PyBullet + OMPL, no mocks).

Ground truth (the simulator's bodies and object poses) is read here only to judge the planner.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pybullet as p
import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import transform_points
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.planning import motion
from nodtamp.planning.motion import (
    Attachment,
    MotionResult,
    PlanningScene,
    interpolate_path,
    to_joint_path,
)
from nodtamp.sim.client import PhysicsClient
from nodtamp.sim.kinematics import FINGERTIP_BEYOND_TCP_M, HOME_JOINTS, JOINT_LOWER, JOINT_UPPER
from nodtamp.tasks import get_task


def down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """TCP pose pointing down (approach -z) at (x, y, z), rotated ``yaw`` about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (x, y, z)
    return T


class Setup:
    """TableClearHard seed 0: the simulator (ground truth, for judging) and a planning scene built from its
    observation only."""

    def __init__(self) -> None:
        task = get_task("TableClearHard")
        self.backend = task.make_backend(task.make_scene(0, split="test"))
        self.observation = self.backend.observe()
        t0 = time.perf_counter()
        self.scene = PlanningScene.from_observation(self.observation)
        self.build_s = time.perf_counter() - t0
        self.world, self.robot = self.backend.world, self.backend.robot
        self.gt_bodies = [o.body_id for o in self.world.objects.values()] + [self.world.table_id]
        self.T_bin = self.world.get_pose("bin")
        self.bin = self.world.objects["bin"].instance
        self.bin_yaw = math.atan2(self.T_bin[1, 0], self.T_bin[0, 0])

    def gt_collisions(self, q: np.ndarray, tol: float = -0.001) -> list:
        """Robot (arm + open hand) penetrating a ground-truth body by more than ``-tol`` metres."""
        hits = self.robot.collisions(q, obstacles=self.gt_bodies, self_collision=False)
        return [c for c in hits if c.distance < tol]

    def ik(self, T: np.ndarray, seed: np.ndarray = HOME_JOINTS) -> np.ndarray:
        sols = self.scene.ik_candidates(T, seed)
        assert len(sols), "test pose unreachable"
        return sols[0]

    def bin_point(self, x: float, y: float, z: float) -> np.ndarray:
        """World point of bin-frame (x, y, z)."""
        return transform_points(self.T_bin, np.array([[x, y, z]]))[0]

    def across_bin(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and goal 5 cm above the table on either side of the bin (hand turned so it fits)."""
        x, y = self.T_bin[0, 3], self.T_bin[1, 3]
        half = self.bin.size_y / 2
        qa = self.ik(down(x, y + half + 0.05, 0.05, math.pi / 2))
        qb = self.ik(down(x, y - half - 0.05, 0.05, math.pi / 2), qa)
        return qa, qb

    def close(self) -> None:
        self.scene.close()
        self.backend.close()


@pytest.fixture(scope="module")
def setup():
    s = Setup()
    yield s
    s.close()


# ------------------------------------------------------------------------------------------------ scene


def test_planner_reads_no_ground_truth(setup):
    # The package's imports are checked in test_motion.py.
    scene = setup.scene
    assert scene.client != setup.backend.client
    # No simulator objects: a bare client (floor, table) with the robot and one body per cloud.
    assert type(scene.physics) is PhysicsClient and not hasattr(scene.physics, "objects")
    assert p.getNumBodies(physicsClientId=scene.client) == 3 + len(scene.object_names)
    assert set(scene.object_names) == set(setup.observation.masks)
    for name in scene.object_names:
        model = scene.obstacle(name)
        assert model.n_boxes < model.n_voxels  # merged
        assert model.voxel_size_m == motion.DEFAULT_VOXEL_M
        np.testing.assert_array_equal(scene.object_pose(name), np.eye(4))
    print(
        f"\nplanning scene built in {setup.build_s:.3f} s: "
        + ", ".join(
            f"{n} {scene.obstacle(n).n_voxels} voxels -> {scene.obstacle(n).n_boxes} boxes" for n in scene.object_names
        )
    )


def test_bin_stays_open(setup):
    scene, b = setup.scene, setup.bin
    # TCP 4 cm below the rim at the bin's centre, the hand along the diagonal: fingers between the walls,
    # above the floor.
    inside = setup.bin_point(0.0, 0.0, b.size_z - 0.04)
    q_in = setup.ik(down(*inside, setup.bin_yaw + math.pi / 4))
    tcp_z = scene.kinematics.fk(q_in)[2, 3]
    assert b.floor + 0.02 < tcp_z - FINGERTIP_BEYOND_TCP_M and tcp_z < b.size_z - 0.03
    assert scene.is_valid(q_in, attached=None), scene.collisions(q_in, attached=None)
    assert not setup.gt_collisions(q_in, tol=0.0)
    # The same height through the +y wall.
    wall = setup.bin_point(0.0, b.size_y / 2 - b.wall / 2, b.size_z - 0.04)
    q_wall = setup.ik(down(*wall, setup.bin_yaw + math.pi / 2))
    assert setup.gt_collisions(q_wall)
    assert not scene.is_valid(q_wall, attached=None)
    hits = scene.collisions(q_wall, attached=None)
    assert hits and {h.b for h in hits} == {"bin"} and all(h.distance_m <= 0 for h in hits)
    # Ignoring the bin (a skill segment touching it) makes it valid.
    assert scene.is_valid(q_wall, attached=None, ignore=("bin",))
    # A margin makes the inside pose invalid once it exceeds the clearance.
    assert not scene.is_valid(q_in, attached=None, margin=0.05)


# ------------------------------------------------------------------------------------------------ planning


def test_plan_around_the_bin_is_collision_free_in_the_simulator(setup):
    scene = setup.scene
    qa, qb = setup.across_bin()
    assert scene.is_valid(qa, attached=None) and scene.is_valid(qb, attached=None)
    # The joint-space line hits the real bin, so planning matters.
    line = interpolate_path(np.stack([qa, qb]), 0.02)
    assert any(setup.gt_collisions(q, tol=-0.005) for q in line)
    assert not scene.straight_line_valid(qa, qb, attached=None)
    res = scene.plan(qa, qb, attached=None, seed=1)
    print(f"\nover the bin: {res.message}, {res.planning_time_s:.3f} s, {res.n_validity_checks} checks, {res.timings}")
    assert isinstance(res, MotionResult) and res.success, res.message
    np.testing.assert_array_equal(res.path[0], qa)
    np.testing.assert_array_equal(res.path[-1], qb)
    assert np.all(res.path >= JOINT_LOWER) and np.all(res.path <= JOINT_UPPER)
    assert res.n_validity_checks > 0 and res.planning_time_s > 0 and res.goal_index == 0
    dense = res.interpolated(0.01)
    assert np.abs(np.diff(dense, axis=0)).max() <= 0.01 + 1e-9
    # Independent checks: the simulator's ground-truth bodies (any penetration > 1 mm) ...
    bad = [(i, setup.gt_collisions(q)) for i, q in enumerate(dense)]
    assert not [b for b in bad if b[1]], bad[:3]
    # ... and the planning scene at a finer resolution.
    assert scene.first_collision(res.path, attached=None, resolution_rad=0.005) is None


def test_start_or_goal_in_collision_names_the_object(setup):
    scene, b = setup.scene, setup.bin
    qa, _ = setup.across_bin()
    wall = setup.bin_point(0.0, b.size_y / 2 - b.wall / 2, b.size_z - 0.04)
    q_wall = setup.ik(down(*wall, setup.bin_yaw + math.pi / 2))
    res = scene.plan(q_wall, qa, attached=None)
    assert not res.success and res.path.shape == (0, 7)
    assert res.message.startswith("start in collision with bin"), res.message
    res = scene.plan(qa, q_wall, attached=None)
    assert not res.success and res.message.startswith("goal in collision with bin"), res.message
    # Several goals: the colliding one is skipped, the path reaches the other (goal_index says which).
    _, qb = setup.across_bin()
    res = scene.plan(qa, np.stack([q_wall, qb]), attached=None, seed=2)
    assert res.success and res.goal_index == 1, res.message
    np.testing.assert_array_equal(res.path[-1], qb)
    res = scene.plan(qa, np.stack([q_wall, q_wall]), attached=None)
    assert not res.success and res.message.startswith("all 2 goals in collision with bin"), res.message
    res = scene.straight_line(qa, q_wall, attached=None)
    assert not res.success and "bin" in res.message
    unchecked = scene.straight_line(qa, q_wall, check=False)
    assert unchecked.success and unchecked.path.shape == (2, 7)


def test_seeded_plans_repeat(setup):
    scene = setup.scene
    qa, qb = setup.across_bin()
    first = scene.plan(qa, qb, attached=None, seed=7, try_straight_line=False)
    other = scene.plan(qa, qb, attached=None, seed=8, try_straight_line=False)
    again = scene.plan(qa, qb, attached=None, seed=7, try_straight_line=False)
    assert first.success and other.success and again.success
    np.testing.assert_array_equal(first.path, again.path)
    assert first.n_validity_checks == again.n_validity_checks


# ------------------------------------------------------------------------------------------------ attachment


def test_held_object_moves_with_the_hand(setup):
    scene, b = setup.scene, setup.bin
    mug = scene.obstacle("mug_1")
    lo, hi = mug.box_lower.min(axis=0), mug.box_upper.max(axis=0)
    cx, cy, top = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]
    # A grasp low over the rim: the fingers overlap the mug's model, which only counts while not held.
    q_grasp = setup.ik(down(cx, cy, top - 0.02))
    assert not scene.is_valid(q_grasp, attached=None)
    held = scene.attachment("mug_1", q_grasp=q_grasp)
    assert scene.is_valid(q_grasp, attached=held)
    same = scene.attachment("mug_1", T_ee_obj=held.T_ee_obj)
    np.testing.assert_allclose(same.T_hand_obj, held.T_hand_obj, atol=1e-12)
    # The hand above the bin wall: free with an empty hand, the hanging mug hits the wall.
    over_wall = setup.bin_point(0.0, b.size_y / 2 - b.wall / 2, b.size_z + 0.03)
    q = setup.ik(down(*over_wall, setup.bin_yaw))
    assert scene.is_valid(q, attached=None)
    assert not scene.is_valid(q, attached=held)
    hits = scene.collisions(q, attached=held)
    assert hits[0].a == "held:mug_1" and hits[0].b == "bin"
    # Stateful attach/detach; the held mug is no static obstacle meanwhile.
    scene.attach("mug_1", q_grasp=q_grasp)
    try:
        assert scene.attached is not None and scene.attached.name == "mug_1"
        assert not scene.is_valid(q) and scene.is_valid(q, attached=None)
        assert scene.is_valid(q_grasp, attached=None)  # mug_1 is in the hand, not on the table
    finally:
        scene.detach()
    assert scene.attached is None and scene.is_valid(q) and not scene.is_valid(q_grasp)
    np.testing.assert_array_equal(scene.object_pose("mug_1"), np.eye(4))


def test_typical_transit_and_transfer_timings(setup):
    """Home -> 10 cm above mug_1 (transit); with mug_1 held, from 15 cm above its grasp to above the bin
    (transfer) and to beside the bin, low (around the bin). Each with the straight-line shortcut and
    with RRT-Connect forced."""
    scene, b = setup.scene, setup.bin
    mug = scene.obstacle("mug_1")
    lo, hi = mug.box_lower.min(axis=0), mug.box_upper.max(axis=0)
    cx, cy, top = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]
    T_pre = down(cx, cy, top + 0.10)
    results = {}
    for forced in (False, True):
        tag = " (RRT forced)" if forced else ""
        transit = scene.plan_to_pose(HOME_JOINTS, T_pre, attached=None, seed=0, try_straight_line=not forced)
        assert transit.success, transit.message
        np.testing.assert_allclose(scene.kinematics.fk(transit.path[-1])[:3, 3], T_pre[:3, 3], atol=1e-3)
        results["transit home -> above mug_1" + tag] = transit
        q_grasp = setup.ik(down(cx, cy, top - 0.01), transit.path[-1])
        held = scene.attachment("mug_1", q_grasp=q_grasp)
        q_lift = setup.ik(down(cx, cy, top + 0.15), q_grasp)
        above_bin = setup.bin_point(0.0, 0.0, b.size_z + (hi[2] - lo[2]) + 0.06)
        transfer = scene.plan_to_pose(
            q_lift, down(*above_bin, setup.bin_yaw), attached=held, seed=0, try_straight_line=not forced
        )
        assert transfer.success, transfer.message
        assert scene.first_collision(transfer.path, attached=held, resolution_rad=0.01) is None
        results["transfer mug_1 -> above bin" + tag] = transfer
    beside = setup.bin_point(0.0, -b.size_y / 2 - 0.08, (hi[2] - lo[2]) + 0.04)
    q_beside = setup.ik(down(*beside, setup.bin_yaw + math.pi / 2), q_lift)
    assert not scene.straight_line_valid(q_lift, q_beside, attached=held)
    around = scene.plan(q_lift, q_beside, attached=held, seed=0)
    assert around.success, around.message
    assert scene.first_collision(around.path, attached=held, resolution_rad=0.01) is None
    results["transfer mug_1 -> beside bin, low (around the bin)"] = around
    for label, r in results.items():
        stages = ", ".join(f"{k} {v:.3f}" for k, v in r.timings.items())
        print(
            f"\n{label}: {r.planning_time_s:.3f} s, {r.n_validity_checks} checks, {len(r.path)} waypoints, "
            f"{r.message}; {stages}"
        )


# ------------------------------------------------------------------------------------------------ execution


def test_planned_path_executes_without_touching_the_bin(setup):
    be, scene = setup.backend, setup.scene
    qa, qb = setup.across_bin()
    res = scene.plan(qa, qb, attached=None, seed=1)
    assert res.success, res.message
    jp = to_joint_path(res.path, max_joint_speed_rad_s=1.0, control_hz=be.controller.control_hz)
    touched: list[str] = []
    bodies = {n: o.body_id for n, o in be.world.objects.items()}

    def watch(info) -> None:
        touched.extend(n for n, bid in bodies.items() if be.robot.touching(bid))

    be.robot.reset(qa)
    be.controller.sync()
    be.controller.callbacks.append(watch)
    try:
        out = be.execute([jp], check_goal=False, settle_s=0.5)
    finally:
        be.controller.callbacks.remove(watch)
        final = be.robot.joint_positions()
        be.robot.reset(HOME_JOINTS)
        be.controller.sync()
    assert out.completed
    assert not touched, sorted(set(touched))
    assert np.abs(final - qb).max() < 0.02


# ------------------------------------------------------------------------------------------------ inputs


def test_bad_inputs_raise_naming_the_valid_choices(setup):
    scene = setup.scene
    with pytest.raises(InvalidInputError, match="shape"):
        scene.plan(np.zeros(6), HOME_JOINTS)
    q_bad = HOME_JOINTS.copy()
    q_bad[3] = 0.5  # joint 4 must stay below -0.0698
    with pytest.raises(InvalidInputError, match=r"q_goal\[0\]\[3\].*-0.0698"):
        scene.plan(HOME_JOINTS, q_bad)
    with pytest.raises(UnknownNameError, match="'bin', 'cabinet', 'mug_0', 'mug_1', 'table'"):
        scene.plan(HOME_JOINTS, HOME_JOINTS, ignore=("bowl",))
    with pytest.raises(UnknownNameError, match="mug_0"):
        scene.attach("mug_9", q_grasp=HOME_JOINTS)
    with pytest.raises(InvalidInputError, match="exactly one"):
        scene.attachment("mug_0")
    with pytest.raises(InvalidInputError, match="attached"):
        scene.is_valid(HOME_JOINTS, attached="mug_0")
    with pytest.raises(InvalidInputError, match="timeout_s"):
        scene.plan(HOME_JOINTS, HOME_JOINTS, timeout_s=0)
    with pytest.raises(InvalidInputError, match="gripper_width"):
        scene.gripper_width = 0.2
    with pytest.raises(InvalidInputError, match="T_hand_obj"):
        Attachment("mug_0", np.ones((4, 4)))
    with pytest.raises(InvalidInputError, match="PointCloud"):
        scene.add_object(np.zeros((10, 3)))


def test_scene_from_clouds_add_replace_remove(setup):
    clouds = segment_point_clouds(setup.observation, 3000, names=["mug_0", "bin"])
    with PlanningScene(clouds.values(), voxel_size_m=0.015, inflate_m=0.005) as scene:
        assert scene.object_names == ("mug_0", "bin")
        assert scene.obstacle("bin").voxel_size_m == 0.015
        shifted = PointCloud("mug_0", "mug", clouds["mug_0"].points + np.float32([0.0, 0.0, 0.3]))
        model = scene.add_object(shifted)
        assert model.box_lower[:, 2].min() > 0.25 and scene.object_names == ("bin", "mug_0")
        scene.remove_object("mug_0")
        assert scene.object_names == ("bin",)
        assert scene.plan(HOME_JOINTS, HOME_JOINTS, attached=None).success
