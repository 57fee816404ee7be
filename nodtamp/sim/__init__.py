"""PyBullet simulation backend: world, Franka Panda, IK, controller, grasping, cameras and rendering.

``PyBulletBackend`` implements ``nodtamp.backend.Backend``. Every PyBullet call passes the world's
physics client id, so several worlds can run in one process.

Importing this package is light: the planning path imports ``nodtamp.sim.kinematics`` (pure Panda
kinematics, numpy only), which runs this file first, so the names below are resolved on first use
(module ``__getattr__``) and PyBullet, the world and the shapes load only when one of them is asked for.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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
    from nodtamp.sim.robot import Collision, PandaRobot
    from nodtamp.sim.world import SimObject, World

# exported name -> the submodule that defines it
_EXPORTS: dict[str, str] = {
    "GoalReport": "backend",
    "PyBulletBackend": "backend",
    "tabletop_cameras": "backend",
    "Controller": "controller",
    "ControlStepInfo": "controller",
    "GraspManager": "grasp",
    "HeldObject": "grasp",
    "HOME_JOINTS": "kinematics",
    "JOINT_LOWER": "kinematics",
    "JOINT_UPPER": "kinematics",
    "T_HAND_TCP": "kinematics",
    "TCP_OFFSET_M": "kinematics",
    "IKResult": "kinematics",
    "PandaKinematics": "kinematics",
    "UnreachablePoseError": "kinematics",
    "Collision": "robot",
    "PandaRobot": "robot",
    "SimObject": "world",
    "World": "world",
}

__all__ = [
    "HOME_JOINTS",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "TCP_OFFSET_M",
    "T_HAND_TCP",
    "Collision",
    "ControlStepInfo",
    "Controller",
    "GoalReport",
    "GraspManager",
    "HeldObject",
    "IKResult",
    "PandaKinematics",
    "PandaRobot",
    "PyBulletBackend",
    "SimObject",
    "UnreachablePoseError",
    "World",
    "tabletop_cameras",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'nodtamp.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"nodtamp.sim.{module}"), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
