"""Grasping: friction first, a fixed constraint only as an aid once both fingers touch the object.

The fingers squeeze with force control and high friction, so an object is held by contact alone. A
PyBullet fixed constraint between the hand and the object (with a bounded force) is added to stop the
slow slip that point contacts on convex hulls suffer, but only when (a) the gripper is commanded
closed and (b) both finger links report contact points with the object (within 1 mm, pushing with
> 0.05 N) for ``attach_after_steps`` consecutive control steps. Closing on air, or touching an
object with one finger, never attaches anything. The constraint is removed when the gripper is
commanded open or when the fingers lose contact with the object for ``detach_after_steps`` control
steps (the object slipped out).

``GraspMode.FRICTION`` never adds the constraint: the object is held by finger friction alone (the grasp
physics ablation). The manager still tracks which object both fingers hold (``held_name``), so records
and recordings read the same in both modes.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pybullet as p

from nodtamp.errors import InvalidInputError
from nodtamp.geometry import invert_pose, pos_quat_xyzw_from_pose, pose_from_pos_quat_xyzw
from nodtamp.sim.robot import HAND_LINK, PandaRobot
from nodtamp.sim.world import World

__all__ = ["GraspManager", "GraspMode", "HeldObject"]


class GraspMode(str, enum.Enum):
    """How a closed gripper holds an object: finger friction plus the bounded fixed-constraint aid
    (``constraint``, the default) or finger friction alone (``friction``)."""

    CONSTRAINT = "constraint"
    FRICTION = "friction"


@dataclass(frozen=True, eq=False)
class HeldObject:
    """An object held in the hand: name, aid constraint id (-1: none, friction only) and ``T_hand_obj``
    (4, 4) at attach time."""

    name: str
    constraint_id: int
    T_hand_obj: np.ndarray
    attached_at_s: float


class GraspManager:
    """Watches finger contacts each control step and attaches/detaches the held object.

    Args:
        world, robot: the simulation.
        max_force_n: force limit of the aid constraint (newtons); bounded so collisions still push
            the object in the hand rather than the constraint overpowering them.
        attach_after_steps: consecutive control steps with both fingers in contact before attaching.
        detach_after_steps: consecutive control steps without contact of both fingers before detaching.
        mode: ``GraspMode.CONSTRAINT`` (the aid as above) or ``GraspMode.FRICTION`` (never a constraint).
    """

    def __init__(
        self,
        world: World,
        robot: PandaRobot,
        max_force_n: float = 150.0,
        attach_after_steps: int = 2,
        detach_after_steps: int = 3,
        mode: GraspMode | str = GraspMode.CONSTRAINT,
    ):
        try:
            self.mode = GraspMode(mode)
        except ValueError:
            raise InvalidInputError("grasp mode", mode, [m.value for m in GraspMode]) from None
        self.world, self.robot = world, robot
        self.max_force_n = max_force_n
        self.attach_after_steps = attach_after_steps
        self.detach_after_steps = detach_after_steps
        self.held: HeldObject | None = None
        self._touch_count: dict[str, int] = {}
        self._lost_count = 0
        self.events: list[tuple[float, str, str]] = []

    def both_fingers_touching(self) -> list[str]:
        """Names of the dynamic objects both fingers touched in the last physics step."""
        out = []
        for name, obj in self.world.objects.items():
            if obj.fixed:
                continue
            left, right = self.robot.finger_contacts(obj.body_id)
            if left and right:
                out.append(name)
        return out

    def update(self) -> None:
        """Call once per control step, after stepping the physics."""
        touching = self.both_fingers_touching()
        if self.held is not None:
            if not self.robot.gripper_closed:
                self.release()
                return
            if self.held.name in touching:
                self._lost_count = 0
            else:
                self._lost_count += 1
                if self._lost_count >= self.detach_after_steps:
                    self.release()
            return
        if not self.robot.gripper_closed:
            self._touch_count.clear()
            return
        for name in list(self._touch_count):
            if name not in touching:
                del self._touch_count[name]
        for name in touching:
            self._touch_count[name] = self._touch_count.get(name, 0) + 1
            if self._touch_count[name] >= self.attach_after_steps:
                self._attach(name)
                break

    def _attach(self, name: str) -> None:
        obj = self.world.object(name)
        c = self.world.client
        ls = p.getLinkState(self.robot.body_id, HAND_LINK, computeForwardKinematics=True, physicsClientId=c)
        # PyBullet places constraint frames relative to the centres of mass: the hand link's inertial
        # frame (ls[0], ls[1]) and the object's base inertial frame (what getBasePositionAndOrientation
        # reports), so the child frame is the identity.
        T_world_hand_com = pose_from_pos_quat_xyzw(np.array(ls[0]), np.array(ls[1]))
        T_world_hand = pose_from_pos_quat_xyzw(np.array(ls[4]), np.array(ls[5]))
        pos, quat = p.getBasePositionAndOrientation(obj.body_id, physicsClientId=c)
        T_world_com = pose_from_pos_quat_xyzw(np.array(pos), np.array(quat))
        parent_pos, parent_quat = pos_quat_xyzw_from_pose(invert_pose(T_world_hand_com) @ T_world_com)
        T_hand_com = invert_pose(T_world_hand) @ T_world_com
        T_hand_obj = T_hand_com @ invert_pose(obj.T_obj_com)
        if self.mode is GraspMode.FRICTION:  # held by the fingers alone: note it, add nothing
            self._held(HeldObject(name, -1, T_hand_obj, self.world.time_s))
            return
        cid = p.createConstraint(
            self.robot.body_id,
            HAND_LINK,
            obj.body_id,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=parent_pos.tolist(),
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=parent_quat.tolist(),
            childFrameOrientation=[0, 0, 0, 1],
            physicsClientId=c,
        )
        p.changeConstraint(cid, maxForce=self.max_force_n, physicsClientId=c)
        self._held(HeldObject(name, cid, T_hand_obj, self.world.time_s))

    def _held(self, held: HeldObject) -> None:
        self.held = held
        self._touch_count.clear()
        self._lost_count = 0
        self.events.append((self.world.time_s, "attach", held.name))

    def release(self) -> None:
        """Remove the aid constraint (if any)."""
        if self.held is None:
            return
        if self.held.constraint_id >= 0:
            p.removeConstraint(self.held.constraint_id, physicsClientId=self.world.client)
        self.events.append((self.world.time_s, "detach", self.held.name))
        self.held = None
        self._lost_count = 0

    @property
    def held_name(self) -> str | None:
        return None if self.held is None else self.held.name
