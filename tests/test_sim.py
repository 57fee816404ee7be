"""PyBullet backend: kinematics vs the URDF, IK accuracy and errors, isolation of worlds, grasping honesty."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from nodtamp.backend import EESetpoints, GripperCommand, JointPath
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import interpolate_poses, make_pose, pose_distance, pose_from_pos_quat_xyzw
from nodtamp.shapes import get_family
from nodtamp.sim import (
    HOME_JOINTS,
    T_HAND_TCP,
    PandaKinematics,
    PandaRobot,
    PyBulletBackend,
    UnreachablePoseError,
    World,
)
from nodtamp.sim.robot import HAND_LINK


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_fk_matches_pybullet_urdf():
    with World() as w:
        r = PandaRobot(w)
        rng = np.random.default_rng(0)
        for _ in range(5):
            q = rng.uniform(r.kinematics.lower, r.kinematics.upper)
            r.reset(q)
            ls = p.getLinkState(r.body_id, HAND_LINK, computeForwardKinematics=True, physicsClientId=w.client)
            T_hand = pose_from_pos_quat_xyzw(np.array(ls[4]), np.array(ls[5]))
            np.testing.assert_allclose(r.kinematics.hand_pose(q), T_hand, atol=1e-6)
            np.testing.assert_allclose(r.T_world_ee(), T_hand @ T_HAND_TCP, atol=1e-6)


def test_jacobian_matches_finite_differences():
    kin = PandaKinematics()
    q = HOME_JOINTS + 0.1
    J = kin.jacobian(q)
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        dp = (kin.fk(q + dq)[:3, 3] - kin.fk(q - dq)[:3, 3]) / (2 * eps)
        np.testing.assert_allclose(J[:3, i], dp, atol=1e-6)


def test_ik_reaches_poses_within_2mm():
    kin = PandaKinematics()
    rng = np.random.default_rng(1)
    for _ in range(8):
        q_true = rng.uniform(kin.lower, kin.upper)
        T = kin.fk(q_true)
        res = kin.ik(T, HOME_JOINTS, rng=rng)
        assert res.success
        assert kin.within_limits(res.q)
        dp, dr = pose_distance(kin.fk(res.q), T)
        assert dp <= 0.002 and dr <= np.radians(0.5)


def test_ik_unreachable_pose_is_reported():
    kin = PandaKinematics()
    far = make_pose(None, [2.0, 0.0, 0.5])
    res = kin.ik(far, n_random=3)
    assert not res.success and res.position_error_m > 0.5
    with pytest.raises(UnreachablePoseError, match=r"unreachable T_world_ee: position \[2.0, 0.0, 0.5\]"):
        kin.ik_or_raise(far, n_random=3)
    with pytest.raises(InvalidInputError, match="T_world_ee"):
        kin.ik(np.eye(3))


def test_two_worlds_in_one_process_do_not_interfere():
    mug = get_family("mug").demo_instance()
    with World() as a, World() as b:
        assert a.client != b.client
        ra, rb = PandaRobot(a), PandaRobot(b)
        a.add_object(mug, make_pose(None, [0.5, 0.0, 0.2]), name="mug")  # falls in world a only
        b.add_object(mug, make_pose(None, [0.5, 0.0, 0.0]), name="mug")
        q = HOME_JOINTS.copy()
        q[0] = 0.5
        ra.command_arm(q)
        a.step(240)
        b.step(10)
        assert a.get_pose("mug")[2, 3] < 0.01
        assert abs(b.get_pose("mug")[2, 3]) < 0.003
        np.testing.assert_allclose(rb.joint_positions(), HOME_JOINTS, atol=1e-3)
        assert abs(ra.joint_positions()[0] - 0.5) < 0.01
        with pytest.raises(UnknownNameError, match="'mug'"):
            b.get_pose("cup")


def test_closing_in_the_air_attaches_nothing():
    with PyBulletBackend(settle_s=0.0) as b:
        b.world.add_object(get_family("mug").demo_instance(), make_pose(None, [0.6, 0.2, 0.0]), name="mug")
        out = b.execute([GripperCommand(True, 40.0, 1.0)])
        assert out.completed
        assert b.grasp.held is None and b.grasp.events == []
        assert b.robot.gripper_width() < 0.002  # the fingers did close


def _handle_pick(b: PyBulletBackend, mug_pose: np.ndarray, close: bool = True) -> None:
    mug = b.world.object("mug").instance
    G = mug_pose @ mug.frame("handle_grasp")
    pre = G.copy()
    pre[:3, 3] -= 0.10 * G[:3, 2]
    lift = G.copy()
    lift[2, 3] += 0.15
    T0 = b.robot.T_world_ee()

    def line(A: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
        return interpolate_poses(A, B, np.linspace(0, 1, n)[1:])

    out = b.execute(
        [
            EESetpoints(line(T0, pre, 40)),
            EESetpoints(line(pre, G, 30)),
            GripperCommand(close, 40.0, 0.8),
            EESetpoints(line(G, lift, 40)),
        ]
    )
    assert out.completed, out.messages
    assert max(s.max_position_error_m for s in out.steps) < 0.005


def test_scripted_handle_pick_lifts_mug_by_friction():
    with PyBulletBackend(settle_s=0.5) as b:
        T_mug = make_pose(_rz(1.8), [0.5, 0.0, 0.0])
        b.world.add_object(get_family("mug").demo_instance(), T_mug, name="mug")
        b.world.settle()
        _handle_pick(b, b.world.get_pose("mug"))
        assert b.grasp.held_name == "mug"
        assert b.robot.finger_contacts(b.world.object("mug").body_id) == (True, True)
        assert b.world.get_pose("mug")[2, 3] > 0.12
        # The aid constraint off, friction alone keeps holding the mug.
        b.grasp.release()
        b.controller.hold(1.0)
        assert b.world.get_pose("mug")[2, 3] > 0.12


def test_friction_grasp_mode_never_adds_a_constraint():
    """The grasp physics ablation: the fingers alone lift the mug; the manager still says it is held."""
    with PyBulletBackend(settle_s=0.5, grasp_mode="friction") as b:
        b.world.add_object(get_family("mug").demo_instance(), make_pose(_rz(1.8), [0.5, 0.0, 0.0]), name="mug")
        b.world.settle()
        _handle_pick(b, b.world.get_pose("mug"))
        assert b.grasp.held_name == "mug" and b.grasp.held.constraint_id == -1
        assert p.getNumConstraints(physicsClientId=b.world.client) == 0
        assert b.world.get_pose("mug")[2, 3] > 0.12
    with pytest.raises(InvalidInputError, match="grasp mode.*'constraint', 'friction'"):
        PyBulletBackend(grasp_mode="glue")


def test_collisions_and_joint_paths():
    with PyBulletBackend(settle_s=0.0) as b:
        r = b.robot
        assert r.collisions() == []
        low = r.kinematics.ik_or_raise(make_pose(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, -0.02]), HOME_JOINTS)
        hits = r.collisions(low)
        assert any(c.other_body == b.world.table_id for c in hits)
        np.testing.assert_allclose(r.joint_positions(), HOME_JOINTS, atol=1e-6)  # state restored
        q = HOME_JOINTS.copy()
        q[0] += 0.3
        out = b.execute([JointPath(np.stack([HOME_JOINTS, q]))])
        assert out.completed
        np.testing.assert_allclose(r.joint_positions(), q, atol=0.01)
        bad = b.execute([JointPath(np.stack([q + 10.0]))])
        assert not bad.completed and "joint limits" in bad.messages[0]


def test_unreachable_setpoint_aborts_with_message():
    with PyBulletBackend(settle_s=0.0) as b:
        out = b.execute([EESetpoints(make_pose(None, [1.5, 0.0, 0.3]))])
        assert not out.success and not out.completed
        assert "unreachable" in out.messages[0]


def test_every_pybullet_call_names_its_client():
    """Several worlds per process only work if no call falls back to PyBullet's default client."""
    import ast
    from pathlib import Path

    import nodtamp.perception
    import nodtamp.sim

    files = [*Path(nodtamp.sim.__file__).parent.glob("*.py"), *Path(nodtamp.perception.__file__).parent.glob("*.py")]
    missing = []
    for f in files:
        for n in ast.walk(ast.parse(f.read_text())):
            if (
                isinstance(n, ast.Call)
                and isinstance(n.func, ast.Attribute)
                and isinstance(n.func.value, ast.Name)
                and n.func.value.id == "p"
                and n.func.attr != "connect"
                and "physicsClientId" not in {k.arg for k in n.keywords}
            ):
                missing.append(f"{f.name}:{n.lineno} p.{n.func.attr}")
    assert missing == []


def test_the_goal_is_judged_once_a_dropped_object_has_come_to_rest():
    from nodtamp.sim.backend import GoalReport

    seen = []

    def goal(backend):
        seen.append(backend.world.at_rest("mug", 0.01, 0.1))
        return GoalReport(seen[-1], {})

    for check_goal in (False, True):
        with PyBulletBackend(settle_s=0.05, settle_max_s=3.0, goal=goal) as b:
            b.world.add_object(get_family("mug").demo_instance(), make_pose(_rz(0.3), [0.5, 0.0, 0.10]), name="mug")
            out = b.execute([], check_goal=check_goal)
            falling = not b.world.at_rest("mug", 0.01, 0.1)
        # Without a goal to judge the backend holds only settle_s: the mug is still falling then.
        assert falling != check_goal
    assert seen == [True] and out.success


def test_importing_the_kinematics_stays_light():
    """The planning path imports ``nodtamp.sim.kinematics``, which runs ``nodtamp/sim/__init__.py``: that
    must not load the world, the backend, the controller or the shapes; the package's names still resolve."""
    import subprocess
    import sys

    code = "import sys, nodtamp.sim.kinematics; print(' '.join(sorted(sys.modules)))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    heavy = [f"nodtamp.sim.{m}" for m in ("world", "backend", "controller", "grasp", "video", "render")]
    assert "nodtamp.sim.kinematics" in loaded
    assert [m for m in loaded if m in heavy or m.startswith(("nodtamp.shapes", "nodtamp.tasks"))] == []
    import nodtamp.sim

    assert nodtamp.sim.PyBulletBackend is PyBulletBackend and "World" in dir(nodtamp.sim)
    assert sorted(nodtamp.sim.__all__) == sorted(nodtamp.sim._EXPORTS)
    for name in nodtamp.sim.__all__:
        assert getattr(nodtamp.sim, name) is not None
    assert not hasattr(nodtamp.sim, "DemoRecorder") and not hasattr(nodtamp.sim, "RecordedSteps")
    with pytest.raises(AttributeError, match="Nope"):
        nodtamp.sim.Nope  # noqa: B018
