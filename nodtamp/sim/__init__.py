"""PyBullet simulation backend: world, Franka Panda, IK, controller, grasping, cameras.

``PyBulletBackend`` implements ``nodtamp.backend.Backend``. Every PyBullet call passes the world's
physics client id, so several worlds can run in one process.
"""

from __future__ import annotations

from nodtamp.sim.backend import GoalReport, PyBulletBackend, tabletop_cameras
from nodtamp.sim.controller import Controller, ControlStepInfo
from nodtamp.sim.grasp import GraspManager, HeldObject
from nodtamp.sim.kinematics import (
    HOME_JOINTS,
    JOINT_LOWER,
    JOINT_UPPER,
    T_HAND_TCP,
    TCP_OFFSET_M,
    IKResult,
    PandaKinematics,
    UnreachablePoseError,
)
from nodtamp.sim.recorder import DemoRecorder, RecordedSteps
from nodtamp.sim.robot import Collision, PandaRobot
from nodtamp.sim.world import SimObject, World

__all__ = [
    "HOME_JOINTS",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "TCP_OFFSET_M",
    "T_HAND_TCP",
    "Collision",
    "ControlStepInfo",
    "Controller",
    "DemoRecorder",
    "GoalReport",
    "GraspManager",
    "HeldObject",
    "IKResult",
    "PandaKinematics",
    "PandaRobot",
    "PyBulletBackend",
    "RecordedSteps",
    "SimObject",
    "UnreachablePoseError",
    "World",
    "tabletop_cameras",
]
