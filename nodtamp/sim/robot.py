"""The simulated Franka Panda: state, joint/finger motors, finger contacts and collision checking.

Loaded from pybullet_data's ``franka_panda/panda.urdf`` with a fixed base. Arm joints 0-6 are position
controlled with the Panda's torque limits (87 N m for joints 1-4, 12 N m for 5-7); the two finger
joints (9, 10, 0-0.04 m each) are driven separately with the same targets and a force limit, so a
closed gripper squeezes what it holds with that force (force control). Kinematics (FK/IK/Jacobian)
come from ``nodtamp.sim.kinematics.PandaKinematics``, whose chain matches this URDF; the TCP is
``T_HAND_TCP`` (0.1034 m along the hand's z-axis, between the fingertip pads).
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pybullet_data

from nodtamp.backend import check_pose_array
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import pos_quat_xyzw_from_pose
from nodtamp.sim.client import PhysicsClient
from nodtamp.sim.kinematics import HOME_JOINTS, PandaKinematics

__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "FINGER_MAX_OPENING",
    "HAND_LINK",
    "LEFT_FINGER_LINK",
    "RIGHT_FINGER_LINK",
    "Collision",
    "PandaRobot",
]

ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
HAND_LINK = 8
LEFT_FINGER_LINK = 9
RIGHT_FINGER_LINK = 10
GRIPPER_LINKS = (HAND_LINK, LEFT_FINGER_LINK, RIGHT_FINGER_LINK)
FINGER_MAX_OPENING = 0.04  # per finger (metres); the gripper opens to 0.08 m
ARM_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
# Rubber-like pads: with 1.5 and a 40 N squeeze, friction holds > 10 kg against slipping.
FINGER_FRICTION = 1.5
# Finger contacts count when the bodies are within 1 mm and push with > 0.05 N: contact points alone
# include separated manifold points (PyBullet keeps points up to its contact threshold).
CONTACT_DISTANCE_M = 0.001
CONTACT_FORCE_N = 0.05


@dataclass(frozen=True)
class Collision:
    """One colliding pair: robot link (-1 = base) against a body/link (``other_body`` may be the robot)."""

    robot_link: int
    other_body: int
    other_link: int
    distance: float


class PandaRobot:
    """A Panda in ``world`` with its base (``panda_link0``) at ``T_world_base`` (default: the world origin).

    Args:
        world: the physics client to load into (a ``PhysicsClient``: the simulator's ``World`` or a
            planning scene's bare client); its client id is used for every call, its ``table_id`` is the
            table the base stands on.
        T_world_base: (4, 4) base pose.
        q: initial arm joints (7,) (default ``HOME_JOINTS``); the gripper starts open.
    """

    def __init__(self, world: PhysicsClient, T_world_base: np.ndarray | None = None, q: np.ndarray | None = None):
        self.world = world
        self.client = world.client
        self.T_world_base = (
            np.eye(4) if T_world_base is None else check_pose_array("T_world_base", T_world_base)
        )
        pos, quat = pos_quat_xyzw_from_pose(self.T_world_base)
        path = f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf"
        self.body_id = p.loadURDF(
            path, pos.tolist(), quat.tolist(), useFixedBase=True, physicsClientId=self.client
        )
        self.kinematics = PandaKinematics(self.T_world_base)
        self.n_joints = p.getNumJoints(self.body_id, physicsClientId=self.client)
        for link in (LEFT_FINGER_LINK, RIGHT_FINGER_LINK):
            p.changeDynamics(
                self.body_id,
                link,
                lateralFriction=FINGER_FRICTION,
                spinningFriction=0.05,
                frictionAnchor=True,
                physicsClientId=self.client,
            )
        for j in range(-1, self.n_joints):
            p.changeDynamics(
                self.body_id, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=self.client
            )
        self._self_pairs = self._self_collision_pairs()
        self.gripper_target_width = 2 * FINGER_MAX_OPENING
        self.gripper_force_n = 40.0
        self.reset(HOME_JOINTS if q is None else q)

    # ----------------------------------------------------------------------------------------- state

    def reset(self, q: np.ndarray, gripper_width: float = 2 * FINGER_MAX_OPENING) -> None:
        """Teleport the arm to joints ``q`` (7,), the fingers to ``gripper_width`` (m), at rest, and hold."""
        q = self._check_q(q)
        half = float(np.clip(gripper_width / 2, 0.0, FINGER_MAX_OPENING))
        for j, v in zip(ARM_JOINTS, q, strict=True):
            p.resetJointState(self.body_id, j, float(v), 0.0, physicsClientId=self.client)
        for j in FINGER_JOINTS:
            p.resetJointState(self.body_id, j, half, 0.0, physicsClientId=self.client)
        self.command_arm(q)
        self.gripper_target_width = 2 * half
        self._command_fingers(half, self.gripper_force_n)

    def _check_q(self, q: object) -> np.ndarray:
        a = np.asarray(q, dtype=float)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise InvalidInputError("q", f"array of shape {a.shape}", "7 finite arm joint angles (radians)")
        return a

    def joint_positions(self) -> np.ndarray:
        """(7,) measured arm joint angles (radians)."""
        states = p.getJointStates(self.body_id, ARM_JOINTS, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        """(7,) measured arm joint velocities (rad/s)."""
        states = p.getJointStates(self.body_id, ARM_JOINTS, physicsClientId=self.client)
        return np.array([s[1] for s in states])

    def finger_positions(self) -> np.ndarray:
        """(2,) finger joint positions (metres from the closed position, each)."""
        states = p.getJointStates(self.body_id, FINGER_JOINTS, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def gripper_width(self) -> float:
        """Distance between the fingertip pads (metres)."""
        return float(self.finger_positions().sum())

    def T_world_ee(self, q: np.ndarray | None = None) -> np.ndarray:
        """TCP pose (4, 4) of joints ``q`` (default: the measured joints)."""
        return self.kinematics.fk(self.joint_positions() if q is None else self._check_q(q))

    def T_world_hand(self, q: np.ndarray | None = None) -> np.ndarray:
        """``panda_hand`` pose (4, 4) of joints ``q`` (default: the measured joints)."""
        return self.kinematics.hand_pose(self.joint_positions() if q is None else self._check_q(q))

    # ----------------------------------------------------------------------------------------- motors

    def command_arm(
        self,
        q: np.ndarray,
        qd: np.ndarray | None = None,
        position_gain: float = 0.3,
        velocity_gain: float = 1.0,
    ) -> None:
        """Joint position targets (7,) (and optional feed-forward velocities (7,)) for the arm motors."""
        q = self._check_q(q)
        qd = np.zeros(7) if qd is None else np.asarray(qd, dtype=float)
        p.setJointMotorControlArray(
            self.body_id,
            ARM_JOINTS,
            p.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=list(ARM_TORQUE_LIMITS),
            positionGains=[position_gain] * 7,
            velocityGains=[velocity_gain] * 7,
            physicsClientId=self.client,
        )

    def command_gripper(self, close: bool, force_n: float = 40.0) -> None:
        """Close (target width 0: squeeze with ``force_n`` N per finger) or open fully."""
        if not (np.isfinite(force_n) and force_n > 0):
            raise InvalidInputError("force_n", force_n, "a finite finger force > 0 (newtons)")
        self.gripper_force_n = float(force_n)
        self.gripper_target_width = 0.0 if close else 2 * FINGER_MAX_OPENING
        self._command_fingers(self.gripper_target_width / 2, force_n)

    @property
    def gripper_closed(self) -> bool:
        """The last gripper command was "close"."""
        return self.gripper_target_width < 1e-9

    def _command_fingers(self, half_width: float, force_n: float) -> None:
        # maxVelocity: 0.1 m/s per finger, so the hand closes from 8 cm in 0.4 s like the real one.
        for j in FINGER_JOINTS:
            p.setJointMotorControl2(
                self.body_id,
                j,
                p.POSITION_CONTROL,
                targetPosition=half_width,
                force=force_n,
                maxVelocity=0.1,
                positionGain=0.05,
                physicsClientId=self.client,
            )

    # ----------------------------------------------------------------------------------------- contacts

    def finger_contacts(self, body_id: int) -> tuple[bool, bool]:
        """(left, right): each finger touched ``body_id`` in the last physics step (within 1 mm, > 0.05 N)."""
        out = []
        for link in (LEFT_FINGER_LINK, RIGHT_FINGER_LINK):
            pts = p.getContactPoints(
                bodyA=self.body_id, bodyB=body_id, linkIndexA=link, physicsClientId=self.client
            )
            out.append(any(c[8] <= CONTACT_DISTANCE_M and c[9] > CONTACT_FORCE_N for c in pts))
        return out[0], out[1]

    def touching(self, body_id: int) -> bool:
        """Any robot link touched ``body_id`` in the last physics step."""
        pts = p.getContactPoints(bodyA=self.body_id, bodyB=body_id, physicsClientId=self.client)
        return any(c[8] <= CONTACT_DISTANCE_M for c in pts)

    # ----------------------------------------------------------------------------------------- collisions

    def _self_collision_pairs(self) -> list[tuple[int, int]]:
        """Link pairs worth checking for self-collision.

        Excluded: parent-child pairs (they overlap at their joint by construction), pairs two joints
        apart along the chain (their meshes overlap at the wrist/elbow housings for every
        configuration), the hand with the fingers and the two fingers with each other (they touch when
        the gripper is closed).
        """
        parent = {}
        for j in range(self.n_joints):
            parent[j] = p.getJointInfo(self.body_id, j, physicsClientId=self.client)[16]
        chain_depth: dict[int, int] = {-1: 0}
        for j in range(self.n_joints):
            chain_depth[j] = chain_depth[parent[j]] + 1
        # Only links with collision geometry (link8 and the grasp target have none).
        links = [-1] + [
            j
            for j in range(self.n_joints)
            if p.getCollisionShapeData(self.body_id, j, physicsClientId=self.client)
        ]

        def ancestors(link: int) -> list[int]:
            out = []
            while link != -1:
                link = parent[link]
                out.append(link)
            return out

        pairs = []
        for a, b in itertools.combinations(links, 2):
            if set(GRIPPER_LINKS) >= {a, b}:
                continue
            # Distance along the kinematic tree; the gripper links count as one body (link 7's child).
            anc_b, anc_a = ancestors(b), ancestors(a)
            if a in anc_b:
                d = anc_b.index(a) + 1
            elif b in anc_a:
                d = anc_a.index(b) + 1
            else:
                d = 99
            if d <= 2 or (a in GRIPPER_LINKS and b == 6) or (b in GRIPPER_LINKS and a == 6):
                continue
            pairs.append((a, b))
        return pairs

    @contextlib.contextmanager
    def configuration(self, q: np.ndarray, attached: tuple[int, np.ndarray] | None = None) -> Iterator[None]:
        """Temporarily put the arm at ``q`` (and an attached body ``(body_id, T_hand_obj_com)`` in the hand)
        for geometric queries; restores joint states and the body's pose and velocity on exit."""
        q = self._check_q(q)
        c = self.client
        saved = p.getJointStates(self.body_id, list(range(self.n_joints)), physicsClientId=c)
        saved_body = None
        if attached is not None:
            body, _ = attached
            saved_body = (
                p.getBasePositionAndOrientation(body, physicsClientId=c),
                p.getBaseVelocity(body, physicsClientId=c),
            )
        try:
            for j, v in zip(ARM_JOINTS, q, strict=True):
                p.resetJointState(self.body_id, j, float(v), 0.0, physicsClientId=c)
            if attached is not None:
                body, T_hand_com = attached
                pos, quat = pos_quat_xyzw_from_pose(self.T_world_hand(q) @ T_hand_com)
                p.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(), physicsClientId=c)
            yield
        finally:
            for j, s in enumerate(saved):
                p.resetJointState(self.body_id, j, s[0], s[1], physicsClientId=c)
            if saved_body is not None:
                (pos, quat), (lin, ang) = saved_body
                p.resetBasePositionAndOrientation(attached[0], pos, quat, physicsClientId=c)  # type: ignore[index]
                p.resetBaseVelocity(attached[0], lin, ang, physicsClientId=c)  # type: ignore[index]

    def collisions(
        self,
        q: np.ndarray | None = None,
        obstacles: Iterable[int] | None = None,
        attached: tuple[int, np.ndarray] | None = None,
        margin: float = 0.0,
        self_collision: bool = True,
    ) -> list[Collision]:
        """Collisions of the robot at joints ``q`` (default: current) within ``margin`` metres.

        Args:
            obstacles: body ids to check against (default: every other body of the world, the table
                included; the base link's contact with the table it stands on is ignored).
            attached: ``(body_id, T_hand_obj_com)`` of a held object, moved with the hand and checked
                against the obstacles and the arm (not against the hand and fingers holding it).
            self_collision: also check non-adjacent link pairs (see ``_self_collision_pairs``).
        """
        c = self.client
        if obstacles is None:
            obstacles = [
                b
                for b in (
                    p.getBodyUniqueId(i, physicsClientId=c) for i in range(p.getNumBodies(physicsClientId=c))
                )
                if b != self.body_id
            ]
        obstacles = [b for b in obstacles if b != self.body_id and (attached is None or b != attached[0])]
        q = self.joint_positions() if q is None else q
        out: list[Collision] = []
        with self.configuration(q, attached):
            for body in obstacles:
                for cp in p.getClosestPoints(self.body_id, body, margin, physicsClientId=c):
                    if cp[3] == -1 and body == self.world.table_id:
                        continue
                    out.append(Collision(cp[3], body, cp[4], cp[8]))
            if self_collision:
                for a, b in self._self_pairs:
                    for cp in p.getClosestPoints(self.body_id, self.body_id, margin, a, b, physicsClientId=c):
                        out.append(Collision(a, self.body_id, b, cp[8]))
            if attached is not None:
                held = attached[0]
                for body in obstacles:
                    for cp in p.getClosestPoints(held, body, margin, physicsClientId=c):
                        out.append(Collision(-2, body, cp[4], cp[8]))
                for cp in p.getClosestPoints(held, self.body_id, margin, physicsClientId=c):
                    if cp[4] not in GRIPPER_LINKS:
                        out.append(Collision(cp[4], held, -1, cp[8]))
        return out

    def in_collision(self, q: np.ndarray | None = None, **kwargs: object) -> bool:
        """True if :meth:`collisions` finds any pair."""
        return bool(self.collisions(q, **kwargs))  # type: ignore[arg-type]
