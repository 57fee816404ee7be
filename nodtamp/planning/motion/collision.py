"""Collision checking of one motion query in a planning scene's PyBullet client.

Validity
    A configuration is valid when, within ``margin`` metres (PyBullet closest points), no robot link
    touches the table (the base link standing on it excepted) or a static obstacle, no non-adjacent link
    pair of the arm touches (the self-collision pairs of ``nodtamp.sim.robot.PandaRobot``), and the held
    object -- its obstacle body moved rigidly with the hand -- touches neither the static obstacles nor
    the arm (the hand and fingers holding it excepted). Which bodies are static obstacles and which one
    is held is resolved by the planning scene for each query (``PlanningScene._query``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pybullet as p

from nodtamp.planning.motion.records import CollisionPair, interpolate_path
from nodtamp.sim.robot import ARM_JOINTS, GRIPPER_LINKS, HAND_LINK

__all__ = ["CollisionChecker", "HeldBody"]

# A held object's body: (body id, name, position (3,), quaternion xyzw (4,) of its frame in the hand frame).
HeldBody = tuple[int, str, list[float], list[float]]


class CollisionChecker:
    """Resolved bodies of one query (attachment, ignored names, margin) and a counting validity test.

    Args:
        client: the PyBullet physics client id.
        robot: the Panda's body id.
        table: the table's body id (the robot base standing on it is no collision).
        static: (body id, name) of every static obstacle checked (the table among them unless ignored).
        held: the held object's body (moved with the hand), or None for an empty hand.
        self_pairs: the arm's link pairs checked for self-collision.
        link_name: a robot link's name from its index (for :meth:`collisions`).
        margin: a pair closer than this many metres counts as a collision.

    ``n_checks`` counts the configurations checked by :meth:`valid` and :meth:`collisions`.
    """

    def __init__(
        self,
        client: int,
        robot: int,
        table: int,
        static: list[tuple[int, str]],
        held: HeldBody | None,
        self_pairs: list[tuple[int, int]],
        link_name: Callable[[int], str],
        margin: float,
    ):
        self.margin = float(margin)
        self.static = static
        self.held = held
        self.n_checks = 0
        self._robot = robot
        self._table = table
        self._self_pairs = self_pairs
        self._client = client
        self._link_name = link_name

    def _place(self, q: Sequence[float]) -> None:
        c, r = self._client, self._robot
        p.resetJointStatesMultiDof(r, ARM_JOINTS, [[float(v)] for v in q], physicsClientId=c)
        if self.held is not None:
            body, _, pos, quat = self.held
            state = p.getLinkState(r, HAND_LINK, computeForwardKinematics=True, physicsClientId=c)
            wpos, wquat = p.multiplyTransforms(state[4], state[5], pos, quat)
            p.resetBasePositionAndOrientation(body, wpos, wquat, physicsClientId=c)

    def valid(self, q: Sequence[float]) -> bool:
        """True when configuration ``q`` (7 joints) is collision-free (stops at the first contact)."""
        self.n_checks += 1
        self._place(q)
        c, r, m = self._client, self._robot, self.margin
        for body, _ in self.static:
            for cp in p.getClosestPoints(r, body, m, physicsClientId=c):
                if not (body == self._table and cp[3] == -1):
                    return False
        if self.held is not None:
            held = self.held[0]
            for body, _ in self.static:
                if p.getClosestPoints(held, body, m, physicsClientId=c):
                    return False
            for cp in p.getClosestPoints(held, r, m, physicsClientId=c):
                if cp[4] not in GRIPPER_LINKS:
                    return False
        for a, b in self._self_pairs:
            if p.getClosestPoints(r, r, m, a, b, physicsClientId=c):
                return False
        return True

    def collisions(self, q: Sequence[float]) -> list[CollisionPair]:
        """Every colliding pair at ``q``, deepest first (one entry per named pair)."""
        self.n_checks += 1
        self._place(q)
        c, r, m = self._client, self._robot, self.margin
        link = self._link_name
        found: dict[tuple[str, str], float] = {}

        def add(a: str, b: str, d: float) -> None:
            found[(a, b)] = min(d, found.get((a, b), math.inf))

        for body, name in self.static:
            for cp in p.getClosestPoints(r, body, m, physicsClientId=c):
                if not (body == self._table and cp[3] == -1):
                    add(link(cp[3]), name, cp[8])
        if self.held is not None:
            held, hname = self.held[0], f"held:{self.held[1]}"
            for body, name in self.static:
                for cp in p.getClosestPoints(held, body, m, physicsClientId=c):
                    add(hname, name, cp[8])
            for cp in p.getClosestPoints(held, r, m, physicsClientId=c):
                if cp[4] not in GRIPPER_LINKS:
                    add(hname, link(cp[4]), cp[8])
        for a, b in self._self_pairs:
            for cp in p.getClosestPoints(r, r, m, a, b, physicsClientId=c):
                add(link(a), link(b), cp[8])
        return [CollisionPair(a, b, d) for (a, b), d in sorted(found.items(), key=lambda kv: kv[1])]

    def motion_valid(self, q0: np.ndarray, q1: np.ndarray, step: float) -> bool:
        """The straight segment q0 -> q1, checked every ``step`` radians (L2), q0 excluded."""
        n = max(1, math.ceil(np.linalg.norm(q1 - q0) / step))
        return all(self.valid(q0 + (i / n) * (q1 - q0)) for i in range(1, n + 1))

    def path_valid(self, path: np.ndarray, step: float) -> bool:
        """Every configuration of ``path`` (M, 7) interpolated every ``step`` radians (L2) is valid."""
        dense = interpolate_path(path, step)
        return all(self.valid(q) for q in dense)
