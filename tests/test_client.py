"""The bare physics client (nodtamp.sim.client): floor and table, lifetime, the base of World, a Panda in it,
and no ground truth on its import path."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pybullet as p
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.sim.client import TABLE_HEIGHT, PhysicsClient
from nodtamp.sim.kinematics import HOME_JOINTS
from nodtamp.sim.robot import PandaRobot
from nodtamp.sim.world import World


def test_a_client_holds_the_floor_and_the_table_top_at_z_0():
    with PhysicsClient() as c:
        assert p.getNumBodies(physicsClientId=c.client) == 2
        lo, hi = p.getAABB(c.table_id, -1, physicsClientId=c.client)
        assert hi[2] == pytest.approx(0.0, abs=1e-6) and lo[2] == pytest.approx(-TABLE_HEIGHT, abs=1e-6)
        floor, _ = p.getBasePositionAndOrientation(c.floor_id, physicsClientId=c.client)
        assert floor[2] == pytest.approx(-TABLE_HEIGHT)
        c.step(24)
        assert c.time_s == pytest.approx(0.1)
    assert not p.isConnected(physicsClientId=c.client)
    c.close()  # idempotent
    with pytest.raises(InvalidInputError, match="time_step"):
        PhysicsClient(time_step=0.1)


def test_a_panda_loads_into_a_bare_client_and_into_a_world():
    with PhysicsClient() as c:
        robot = PandaRobot(c)
        assert robot.world is c and robot.client == c.client
        np.testing.assert_allclose(robot.joint_positions(), HOME_JOINTS, atol=1e-9)
        assert not robot.collisions(HOME_JOINTS)  # standing on the table is no collision
    with World() as w:
        assert isinstance(w, PhysicsClient) and w.objects == {}
        assert p.getNumBodies(physicsClientId=w.client) == 2
        assert PandaRobot(w).world is w


def test_the_client_and_the_robot_load_no_ground_truth():
    code = (
        "import sys\n"
        "import nodtamp.sim.client, nodtamp.sim.robot, nodtamp.sim.kinematics\n"
        "print('\\n'.join(m for m in sys.modules if m.startswith('nodtamp')))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = set(r.stdout.split())
    for banned in (
        "nodtamp.shapes",
        "nodtamp.tasks",
        "nodtamp.sim.world",
        "nodtamp.sim.backend",
        "nodtamp.sim.recorder",
    ):
        assert banned not in loaded, sorted(loaded)
