"""Motion planning between skill segments: OMPL RRT-Connect in the Panda's joint space, collision-checked
in a PyBullet *planning scene* built from perceived point clouds only.

NOD-TAMP adapts the contact-rich parts of demonstrations (skill segments) to the scene; the free-space
motions joining them (transit with an empty hand, transfer with a held object) are planned here.

Planning scene
    :class:`PlanningScene` owns its own PyBullet ``DIRECT`` client (a fresh ``nodtamp.sim.World``: the
    floor plane and the table box, whose top is the plane z = 0 -- robot workspace knowledge, not
    perception) with a Panda model at ``T_world_base`` and one static obstacle body per perceived object.
    It never reads ground-truth meshes or poses: the only inputs are ``nodtamp.perception.PointCloud``s
    (world-frame points), the robot's joint state and gripper width.

Obstacle representation (:func:`voxel_boxes`)
    Each cloud is voxelised on a world-aligned grid of edge ``voxel_size_m`` (default 1 cm): a voxel is
    occupied when a point falls into it. A morphological closing (3x3x3 cube) fills pinholes left by
    sparse sampling (gaps up to 2 voxels wide are bridged; openings wider than that -- a bin's top, the
    cabinet's side opening -- stay open). Occupied voxels are merged greedily into disjoint axis-aligned
    boxes (runs along z, then y, then x), optionally inflated by ``inflate_m`` on every side, clipped to
    z >= 1 mm (the table top), and loaded as one PyBullet body whose single link is a compound of those
    boxes. So containers stay open (a hand fits between a bin's walls above its floor), unlike a convex
    hull. Resolution: a surface is represented up to one voxel thick and up to one voxel beyond the true
    surface (conservative by <= ``voxel_size_m``); unseen (occluded) parts of an object are not
    obstacles. The object frame of a perceived object is the world frame it was perceived in (its
    cloud's frame), so its initial pose ``T_world_obj`` is the identity.

Validity (:meth:`PlanningScene.is_valid`)
    A configuration is valid when, within ``margin`` metres (PyBullet closest points), no robot link
    touches the table (the base link standing on it excepted) or a static obstacle, no non-adjacent link
    pair of the arm touches (the self-collision pairs of ``nodtamp.sim.PandaRobot``), and the held
    object -- its obstacle body moved rigidly with the hand -- touches neither the static obstacles nor
    the arm (the hand and fingers holding it excepted). Names in ``ignore`` (objects or ``"table"``)
    are not checked. A held object is removed from the static obstacles: the one of the query
    (``attached=``) and the one the scene holds (:meth:`PlanningScene.attach`), also when a query
    overrides it with ``attached=None``.

Planning (:meth:`PlanningScene.plan`)
    Start and goal are checked first (a failure names the colliding pairs). If the straight joint-space
    line is valid it is returned; otherwise OMPL RRT-Connect plans in the 7-D box of the Panda's joint
    limits with a discrete motion validator whose step is ``resolution_rad`` (L2 norm over the joints,
    so every joint moves at most that much between checks; default 0.02 rad = 1.15 deg), then OMPL's
    ``PathSimplifier`` (rope shortcuts and vertex reduction, then B-spline smoothing and collapsing
    close vertices, one deterministic pass each), then the densely interpolated result is
    re-checked at half that step; if the smoothed path fails that check the shortcut one, then the raw
    RRT-Connect path, is returned instead.

Determinism: OMPL's random generators are seeded through ``ompl.util.RNG.setSeed`` before any OMPL
object of a query is created, so a query repeats exactly for the same seed and scene (checked by the
tests). The seed is process-global OMPL state: do not plan from several threads at once.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from nodtamp.backend import JointPath, Observation, check_pose_array
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, pos_quat_xyzw_from_pose
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER, T_HAND_TCP
from nodtamp.sim.robot import ARM_JOINTS, FINGER_JOINTS, FINGER_MAX_OPENING, GRIPPER_LINKS, HAND_LINK, PandaRobot
from nodtamp.sim.world import World

__all__ = [
    "DEFAULT_RESOLUTION_RAD",
    "DEFAULT_VOXEL_M",
    "SCENE_ATTACHMENT",
    "TABLE",
    "Attachment",
    "CollisionPair",
    "MotionResult",
    "ObstacleModel",
    "PlanningScene",
    "interpolate_path",
    "to_joint_path",
    "voxel_boxes",
]

DEFAULT_VOXEL_M = 0.01
DEFAULT_RESOLUTION_RAD = 0.02
TABLE = "table"
TABLE_TOP_Z = 0.0
# Boxes of perceived objects start this far above the table top, so an object resting on the table (or
# held at its grasp) does not touch the table in the model.
_TABLE_CLEARANCE_M = 0.001
_FINAL_CHECK_FRACTION = 0.5
_NO_PATH = np.zeros((0, 7))
_NO_PATH.setflags(write=False)


class _SceneAttachment:
    """Sentinel: use the scene's current attachment (set by :meth:`PlanningScene.attach`)."""

    def __repr__(self) -> str:
        return "SCENE_ATTACHMENT"


SCENE_ATTACHMENT = _SceneAttachment()


# ------------------------------------------------------------------------------------------------ records


@dataclass(frozen=True, eq=False)
class ObstacleModel:
    """The collision model of one perceived object: disjoint axis-aligned boxes in its object frame.

    Fields:
        name, category: from the point cloud.
        box_lower, box_upper: (B, 3) box corners in metres, object frame (the world frame the cloud was
            perceived in).
        voxel_size_m: voxel edge of the occupancy grid the boxes were merged from.
        n_voxels: occupied voxels (after hole closing).
        n_points: points of the source cloud.
    """

    name: str
    category: str
    box_lower: np.ndarray
    box_upper: np.ndarray
    voxel_size_m: float
    n_voxels: int
    n_points: int

    @property
    def n_boxes(self) -> int:
        return len(self.box_lower)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which object-frame points (N, 3) lie inside a box."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        inside = (pts[:, None, :] >= self.box_lower[None]) & (pts[:, None, :] <= self.box_upper[None])
        return inside.all(axis=2).any(axis=1)


@dataclass(frozen=True, eq=False)
class Attachment:
    """An object held in the hand.

    Fields:
        name: the scene object.
        T_hand_obj: (4, 4) its object frame in the ``panda_hand`` frame (constant while held).
    """

    name: str
    T_hand_obj: np.ndarray

    def __post_init__(self) -> None:
        T = np.array(check_pose_array("Attachment.T_hand_obj", self.T_hand_obj), dtype=float)
        if T.shape != (4, 4):
            raise InvalidInputError("Attachment.T_hand_obj", f"array of shape {T.shape}", "one (4, 4) pose")
        T.setflags(write=False)
        object.__setattr__(self, "T_hand_obj", T)

    @property
    def T_ee_obj(self) -> np.ndarray:
        """(4, 4) the object frame in the TCP frame."""
        return invert_pose(T_HAND_TCP) @ self.T_hand_obj


@dataclass(frozen=True)
class CollisionPair:
    """One colliding pair within the query margin.

    Fields:
        a: a robot link (``"panda_hand"``, ...) or ``"held:<name>"`` for the held object.
        b: an object name, ``"table"``, or a robot link (self-collision / held object against the arm).
        distance_m: signed distance (negative = penetration).
    """

    a: str
    b: str
    distance_m: float

    def __str__(self) -> str:
        return f"{self.a}-{self.b} ({self.distance_m * 1000:+.1f} mm)"


@dataclass(frozen=True, eq=False)
class MotionResult:
    """Outcome of a motion query.

    Fields:
        success: a collision-free path was found.
        path: (M, 7) joint waypoints in radians from start to goal (piecewise linear; (0, 7) on failure).
        planning_time_s: wall-clock seconds of the whole query.
        n_validity_checks: configurations collision-checked (planner, simplifier and final re-check).
        message: why it failed (e.g. ``"start in collision with bin: panda_hand-bin (-4.0 mm)"``) or how
            it succeeded (``"straight line"``, ``"RRTConnect, 12 -> 4 waypoints"``).
        goal_index: which goal of the query the path reaches (-1 on failure).
        timings: seconds per stage (``"solve_s"``, ``"simplify_s"``, ``"check_s"``, ``"ik_s"``).
    """

    success: bool
    path: np.ndarray
    planning_time_s: float
    n_validity_checks: int
    message: str = ""
    goal_index: int = -1
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.array(self.path, dtype=float).reshape(-1, 7)
        a.setflags(write=False)
        object.__setattr__(self, "path", a)

    def interpolated(self, max_step_rad: float = DEFAULT_RESOLUTION_RAD) -> np.ndarray:
        """(N, 7) the path subdivided so consecutive configurations are at most ``max_step_rad`` apart (L2)."""
        return interpolate_path(self.path, max_step_rad) if len(self.path) else self.path


# ------------------------------------------------------------------------------------------------ voxels


def _merge_voxels(occ: np.ndarray) -> list[tuple[int, int, int, int, int, int]]:
    """Greedy disjoint box cover of a boolean grid: (i0, j0, k0, i1, j1, k1) half-open index boxes."""
    left = occ.copy()
    nx, ny, nz = occ.shape
    out = []
    for i, j, k in np.argwhere(occ):
        if not left[i, j, k]:
            continue
        k1 = k + 1
        while k1 < nz and left[i, j, k1]:
            k1 += 1
        j1 = j + 1
        while j1 < ny and left[i, j1, k:k1].all():
            j1 += 1
        i1 = i + 1
        while i1 < nx and left[i1, j:j1, k:k1].all():
            i1 += 1
        left[i:i1, j:j1, k:k1] = False
        out.append((int(i), int(j), int(k), int(i1), int(j1), int(k1)))
    return out


def voxel_boxes(
    points: np.ndarray,
    voxel_size_m: float = DEFAULT_VOXEL_M,
    *,
    close_holes: bool = True,
    inflate_m: float = 0.0,
    min_z: float | None = TABLE_TOP_Z + _TABLE_CLEARANCE_M,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Occupancy voxelisation of a point cloud merged into boxes (see the module docstring).

    Args:
        points: (N, 3) points in metres.
        voxel_size_m: voxel edge on a grid aligned with the frame's origin.
        close_holes: morphological closing with a 3x3x3 cube (fills pinholes; bridges gaps <= 2 voxels).
        inflate_m: grow every box by this much on each side (a conservative margin, metres).
        min_z: clip box bottoms to this height (None: no clipping).

    Returns: (box_lower (B, 3), box_upper (B, 3), number of occupied voxels).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InvalidInputError("points", f"array of shape {pts.shape}", "finite points of shape (N, 3), N >= 1")
    if not (np.isfinite(voxel_size_m) and 0.002 <= voxel_size_m <= 0.1):
        raise InvalidInputError("voxel_size_m", voxel_size_m, "a voxel edge in [0.002, 0.1] metres")
    if not (np.isfinite(inflate_m) and 0.0 <= inflate_m <= 0.1):
        raise InvalidInputError("inflate_m", inflate_m, "an inflation in [0, 0.1] metres")
    keys = np.floor(pts / voxel_size_m).astype(np.int64)
    pad = 2
    origin = keys.min(axis=0) - pad
    idx = keys - origin
    occ = np.zeros(tuple(idx.max(axis=0) + 1 + pad), dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if close_holes:
        from scipy.ndimage import binary_closing

        occ = binary_closing(occ, structure=np.ones((3, 3, 3), dtype=bool))
    boxes = np.array(_merge_voxels(occ), dtype=np.int64).reshape(-1, 6)
    lower = (boxes[:, :3] + origin) * voxel_size_m - inflate_m
    upper = (boxes[:, 3:] + origin) * voxel_size_m + inflate_m
    if min_z is not None:
        lower[:, 2] = np.maximum(lower[:, 2], min_z)
        keep = upper[:, 2] > lower[:, 2] + 1e-6
        lower, upper = lower[keep], upper[keep]
    return lower, upper, int(occ.sum())


def _load_box_body(client: int, lower: np.ndarray, upper: np.ndarray, visual: bool) -> int:
    """A static PyBullet body (one link, a compound of boxes) at the origin.

    Loaded from a temporary URDF: ``createCollisionShapeArray`` silently keeps only 16 shapes."""
    centres, sizes = (lower + upper) / 2, upper - lower
    lines = [
        '<?xml version="1.0"?>',
        '<robot name="perceived_obstacle">',
        '<link name="base">',
        '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
    ]
    for c, s in zip(centres, sizes, strict=True):
        geom = (
            f'<origin xyz="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}"/>'
            f'<geometry><box size="{s[0]:.6f} {s[1]:.6f} {s[2]:.6f}"/></geometry>'
        )
        lines.append(f"<collision>{geom}</collision>")
        if visual:
            lines.append(f'<visual>{geom}<material name="m"><color rgba="0.4 0.7 0.4 0.6"/></material></visual>')
    lines += ["</link>", "</robot>"]
    with tempfile.TemporaryDirectory(prefix="nodtamp_obstacle_") as d:
        path = os.path.join(d, "obstacle.urdf")
        with open(path, "w") as f:
            f.write("\n".join(lines))
        body = p.loadURDF(path, useFixedBase=True, physicsClientId=client)
    n_shapes = len(p.getCollisionShapeData(body, -1, physicsClientId=client))
    if n_shapes != len(lower):
        raise RuntimeError(f"PyBullet loaded {n_shapes} of {len(lower)} obstacle boxes")
    return body


# ------------------------------------------------------------------------------------------------ paths


def interpolate_path(path: np.ndarray, max_step_rad: float = DEFAULT_RESOLUTION_RAD) -> np.ndarray:
    """(N, 7) ``path`` (M, 7) with every segment subdivided so consecutive configurations are at most
    ``max_step_rad`` apart (L2 norm over the joints, the metric of the planner's motion checks)."""
    a = _check_path("path", path)
    if not (np.isfinite(max_step_rad) and max_step_rad > 0):
        raise InvalidInputError("max_step_rad", max_step_rad, "a step > 0 (radians)")
    out = [a[:1]]
    for q0, q1 in zip(a[:-1], a[1:], strict=True):
        n = max(1, math.ceil(np.linalg.norm(q1 - q0) / max_step_rad))
        s = np.arange(1, n + 1)[:, None] / n
        out.append(q0 + s * (q1 - q0))
    return np.concatenate(out)


def _check_path(name: str, path: object) -> np.ndarray:
    a = np.asarray(path, dtype=float)
    if a.ndim != 2 or a.shape[1] != 7 or len(a) == 0 or not np.all(np.isfinite(a)):
        raise InvalidInputError(name, f"array of shape {a.shape}", "finite joint waypoints of shape (M, 7), M >= 1")
    return a


def to_joint_path(
    path: np.ndarray,
    max_joint_speed_rad_s: float = 1.0,
    control_hz: float = 20.0,
    *,
    max_joint_accel_rad_s2: float = 3.0,
) -> JointPath:
    """Time-parametrise joint waypoints into the set-points the backend's controller tracks, one per
    control step.

    The path (M, 7) is followed piecewise linearly at a path speed such that no joint exceeds
    ``max_joint_speed_rad_s`` (the segment length is the max-norm joint change), with smooth start and
    stop: the path speed ramps up and down along half a cosine over ``ramp = pi/2 * v / a`` seconds, so
    along a segment no joint accelerates faster than ``max_joint_accel_rad_s2``; short paths never reach
    full speed. The speed is not reduced at interior waypoints: the direction changes there within one
    control step (the planner's B-spline smoothing rounds its corners).
    Keep the speed within the controller's per-step limit (``nodtamp.sim.Controller``: 0.06 rad per
    step, 1.2 rad/s at 20 Hz), or it subdivides the steps itself.

    Returns: a ``JointPath`` with ceil(duration * control_hz) + 1 waypoints (K, 7), the first and last
    exactly the path's ends.
    """
    a = _check_path("path", path)
    for name, v in (
        ("max_joint_speed_rad_s", max_joint_speed_rad_s),
        ("control_hz", control_hz),
        ("max_joint_accel_rad_s2", max_joint_accel_rad_s2),
    ):
        if not (np.isfinite(v) and v > 0):
            raise InvalidInputError(name, v, "a finite value > 0")
    seg = np.abs(np.diff(a, axis=0)).max(axis=1) if len(a) > 1 else np.zeros(0)
    s_knots = np.concatenate([[0.0], np.cumsum(seg)])
    S = float(s_knots[-1])
    if S < 1e-9:
        return JointPath(a[:1])
    v = float(max_joint_speed_rad_s)
    ramp = math.pi / 2 * v / float(max_joint_accel_rad_s2)
    if S < v * ramp:  # no cruise phase: lower the peak speed, keep the acceleration bound
        v = math.sqrt(S * 2 * float(max_joint_accel_rad_s2) / math.pi)
        ramp = math.pi / 2 * v / float(max_joint_accel_rad_s2)
    duration = S / v + ramp
    n = max(1, math.ceil(duration * control_hz - 1e-9))
    t = np.minimum(np.arange(n + 1) / control_hz, duration)

    def up(tt: np.ndarray) -> np.ndarray:  # distance covered during the ramp-up after tt seconds
        return v * (tt / 2 - ramp / (2 * math.pi) * np.sin(math.pi * tt / ramp))

    s = np.where(
        t < ramp, up(np.minimum(t, ramp)), np.where(t > duration - ramp, S - up(np.clip(duration - t, 0, ramp)), 0.0)
    )
    cruise = (t >= ramp) & (t <= duration - ramp)
    s = np.where(cruise, v * ramp / 2 + v * (t - ramp), s)
    s = np.clip(s, 0.0, S)
    s[-1] = S
    q = np.stack([np.interp(s, s_knots, a[:, j]) for j in range(7)], axis=1)
    q[0], q[-1] = a[0], a[-1]
    return JointPath(q)


# ------------------------------------------------------------------------------------------------ scene


@dataclass(eq=False)
class _SceneObject:
    model: ObstacleModel
    body_id: int
    T_world_obj: np.ndarray


class _Query:
    """Resolved bodies of one query (attachment, ignored names, margin) and a counting validity test."""

    def __init__(self, scene: PlanningScene, attachment: Attachment | None, ignore: frozenset[str], margin: float):
        self.scene = scene
        self.margin = float(margin)
        # Neither the object held in this query nor the one the scene holds (attach()) is a static obstacle.
        in_hand = {a.name for a in (attachment, scene._attachment) if a is not None}
        self.static: list[tuple[int, str]] = []
        if TABLE not in ignore:
            self.static.append((scene.world.table_id, TABLE))
        for name, obj in scene._objects.items():
            if name not in in_hand and name not in ignore:
                self.static.append((obj.body_id, name))
        self.held: tuple[int, str, list[float], list[float]] | None = None
        if attachment is not None and attachment.name not in ignore:
            pos, quat = pos_quat_xyzw_from_pose(attachment.T_hand_obj)
            self.held = (scene._objects[attachment.name].body_id, attachment.name, pos.tolist(), quat.tolist())
        self.n_checks = 0
        self._robot = scene.robot.body_id
        self._table = scene.world.table_id
        self._self_pairs = scene._self_pairs
        self._client = scene.client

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
        link = self.scene._link_name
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
        dense = interpolate_path(path, step)
        return all(self.valid(q) for q in dense)


def _describe(pairs: Sequence[CollisionPair], limit: int = 4) -> str:
    objects = []
    for pr in pairs:
        for side in (pr.b, pr.a):
            if not side.startswith("panda_") and side not in objects:
                objects.append(side)
    what = ", ".join(objects) if objects else "itself (self-collision)"
    detail = ", ".join(str(pr) for pr in pairs[:limit]) + (", ..." if len(pairs) > limit else "")
    return f"with {what}: {detail}"


@contextlib.contextmanager
def _ompl_seeded(seed: int | None) -> Iterator[None]:
    """Seed OMPL's process-wide random generators (silencing its "already started" message: the seed
    generator is re-seeded nonetheless, so what is created afterwards repeats); OMPL logs warnings and
    errors only inside the block."""
    level = ou.getLogLevel()
    try:
        if seed is not None:
            ou.setLogLevel(ou.LOG_NONE)
            ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)  # OMPL ignores seed 0
        ou.setLogLevel(ou.LOG_WARN if level.value < ou.LOG_WARN.value else level)  # no Info/Debug lines
        yield
    finally:
        ou.setLogLevel(level)


def _states(path: og.PathGeometric) -> np.ndarray:
    return np.array([[s[i] for i in range(7)] for s in path.getStates()])


def _simplify(simplifier: og.PathSimplifier, path: og.PathGeometric) -> list[tuple[np.ndarray, str]]:
    """OMPL path simplification in place; returns the candidate paths, most simplified first.

    Shortcutting (rope shortcuts, then vertex reduction), then one round of B-spline smoothing and
    collapsing of close vertices (which shortcuts further between the smoothed vertices). One pass of
    each, no time-based loop, so a seeded query repeats."""
    n_raw = path.getStateCount()
    simplifier.ropeShortcutPath(path)
    simplifier.reduceVertices(path)
    shortcut = _states(path)
    simplifier.smoothBSpline(path, 1)
    simplifier.collapseCloseVertices(path)
    smooth = _states(path)
    return [
        (smooth, f"RRTConnect, {n_raw} -> {len(smooth)} waypoints (shortcut + smoothed)"),
        (shortcut, f"RRTConnect, {n_raw} -> {len(shortcut)} waypoints (shortcut)"),
    ]


class PlanningScene:
    """A PyBullet collision world for motion planning, built from perceived point clouds only.

    Args:
        clouds: the perceived objects (``PointCloud``s, or a name -> ``PointCloud`` mapping); each becomes
            one static obstacle body (see :func:`voxel_boxes`).
        voxel_size_m: voxel edge of the obstacle models (default 1 cm).
        inflate_m: grow every obstacle box by this much on each side (default 0; prefer the per-query
            ``margin``).
        close_holes: fill pinholes of sparse clouds (see :func:`voxel_boxes`).
        gripper_width: finger opening in metres for every check (0 to 0.08; change with
            :attr:`gripper_width`).
        T_world_base: (4, 4) robot base pose (default: the world origin, as in ``nodtamp.sim``).
        gui: open a PyBullet GUI for debugging (one per process) instead of ``DIRECT``.

    The scene owns its physics client (:attr:`client`); close it with :meth:`close` or a ``with`` block.
    """

    def __init__(
        self,
        clouds: Mapping[str, PointCloud] | Iterable[PointCloud] = (),
        *,
        voxel_size_m: float = DEFAULT_VOXEL_M,
        inflate_m: float = 0.0,
        close_holes: bool = True,
        gripper_width: float = 2 * FINGER_MAX_OPENING,
        T_world_base: np.ndarray | None = None,
        gui: bool = False,
    ):
        self.voxel_size_m = float(voxel_size_m)
        self.inflate_m = float(inflate_m)
        self.close_holes = bool(close_holes)
        self.world = World(gui=gui)
        self.client = self.world.client
        self._gui = gui
        try:
            self.robot = PandaRobot(self.world, T_world_base)
            self.kinematics = self.robot.kinematics
            c = self.client
            self._link_names = {-1: "panda_link0"}
            for j in range(self.robot.n_joints):
                self._link_names[j] = p.getJointInfo(self.robot.body_id, j, physicsClientId=c)[12].decode()
            # The arm's self-collision pairs as the simulator defines them (non-adjacent links).
            self._self_pairs: list[tuple[int, int]] = list(self.robot._self_pairs)
            self._objects: dict[str, _SceneObject] = {}
            self._attachment: Attachment | None = None
            self._gripper_width = 2 * FINGER_MAX_OPENING
            self.gripper_width = gripper_width
            for cloud in clouds.values() if isinstance(clouds, Mapping) else clouds:
                self.add_object(cloud)
        except Exception:
            self.world.close()
            raise

    @classmethod
    def from_observation(
        cls,
        observation: Observation,
        *,
        n_points: int = 6000,
        noise_sigma_m: float = 0.0,
        rng: np.random.Generator | int | None = 0,
        **kwargs: object,
    ) -> PlanningScene:
        """Segment ``observation`` into clouds of ``n_points`` points per object (dense, so the voxel
        model has few holes; objects not visible are skipped) and build the scene; the gripper width is
        the observed one. ``kwargs`` go to the constructor."""
        if not isinstance(observation, Observation):
            raise InvalidInputError("observation", type(observation).__name__, "a nodtamp.backend.Observation")
        clouds = segment_point_clouds(observation, n_points, noise_sigma_m=noise_sigma_m, rng=rng, skip_missing=True)
        kwargs.setdefault("gripper_width", observation.gripper_width)
        return cls(clouds, **kwargs)  # type: ignore[arg-type]

    # ----------------------------------------------------------------------------------------- lifetime

    def close(self) -> None:
        """Disconnect the scene's physics client (idempotent)."""
        self.world.close()

    def __enter__(self) -> PlanningScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------- objects

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._objects)

    def add_object(self, cloud: PointCloud) -> ObstacleModel:
        """Add (or replace, by name) the obstacle built from ``cloud`` at its perceived pose."""
        if not isinstance(cloud, PointCloud):
            raise InvalidInputError("cloud", type(cloud).__name__, "a nodtamp.perception.PointCloud")
        if cloud.name == TABLE:
            raise InvalidInputError("cloud.name", repr(cloud.name), f"an object name other than {TABLE!r}")
        lower, upper, n_vox = voxel_boxes(
            cloud.points, self.voxel_size_m, close_holes=self.close_holes, inflate_m=self.inflate_m
        )
        if len(lower) == 0:
            raise InvalidInputError(f"cloud {cloud.name!r}", "points all below the table top", "points above z = 0")
        if cloud.name in self._objects:
            self.remove_object(cloud.name)
        model = ObstacleModel(cloud.name, cloud.category, lower, upper, self.voxel_size_m, n_vox, len(cloud))
        for a in (model.box_lower, model.box_upper):
            a.setflags(write=False)
        body = _load_box_body(self.client, lower, upper, visual=self._gui)
        self._objects[cloud.name] = _SceneObject(model, body, np.eye(4))
        return model

    def remove_object(self, name: str) -> None:
        obj = self._object(name)
        if self._attachment is not None and self._attachment.name == name:
            self._attachment = None
        p.removeBody(obj.body_id, physicsClientId=self.client)
        del self._objects[name]

    def obstacle(self, name: str) -> ObstacleModel:
        """The obstacle model of object ``name``."""
        return self._object(name).model

    def object_pose(self, name: str) -> np.ndarray:
        """(4, 4) ``T_world_obj`` of the object's model now (identity until moved by :meth:`detach`)."""
        return self._object(name).T_world_obj.copy()

    def body_id(self, name: str) -> int:
        """PyBullet body id of object ``name`` (or ``"table"``) in :attr:`client`."""
        return self.world.table_id if name == TABLE else self._object(name).body_id

    def _object(self, name: str) -> _SceneObject:
        try:
            return self._objects[name]
        except (KeyError, TypeError):
            raise UnknownNameError("planning-scene object", name, self._objects) from None

    # ----------------------------------------------------------------------------------------- gripper

    @property
    def gripper_width(self) -> float:
        """Finger opening (metres) used in every check."""
        return self._gripper_width

    @gripper_width.setter
    def gripper_width(self, width: float) -> None:
        w = float(width)
        if not (np.isfinite(w) and -1e-6 <= w <= 2 * FINGER_MAX_OPENING + 1e-6):
            raise InvalidInputError("gripper_width", width, f"a width in [0, {2 * FINGER_MAX_OPENING}] metres")
        self._gripper_width = float(np.clip(w, 0.0, 2 * FINGER_MAX_OPENING))
        for j in FINGER_JOINTS:
            p.resetJointState(self.robot.body_id, j, self._gripper_width / 2, 0.0, physicsClientId=self.client)

    # ----------------------------------------------------------------------------------------- attachment

    @property
    def attached(self) -> Attachment | None:
        """The object attached with :meth:`attach`, if any."""
        return self._attachment

    def attachment(
        self,
        name: str,
        T_ee_obj: np.ndarray | None = None,
        *,
        T_hand_obj: np.ndarray | None = None,
        q_grasp: np.ndarray | None = None,
    ) -> Attachment:
        """An :class:`Attachment` of object ``name`` (without attaching it), from exactly one of:

        * ``T_ee_obj`` (4, 4): the object frame in the TCP frame,
        * ``T_hand_obj`` (4, 4): the object frame in the ``panda_hand`` frame,
        * ``q_grasp`` (7,): the joints at which the hand grasps the object where it is now.
        """
        obj = self._object(name)
        given = [x is not None for x in (T_ee_obj, T_hand_obj, q_grasp)]
        if sum(given) != 1:
            raise InvalidInputError(
                "attachment", f"{sum(given)} of T_ee_obj, T_hand_obj, q_grasp", "exactly one of them"
            )
        if T_ee_obj is not None:
            T = T_HAND_TCP @ self._pose("T_ee_obj", T_ee_obj)
        elif T_hand_obj is not None:
            T = self._pose("T_hand_obj", T_hand_obj)
        else:
            q = self._check_q("q_grasp", q_grasp)
            T = invert_pose(self.kinematics.hand_pose(q)) @ obj.T_world_obj
        return Attachment(name, T)

    def attach(
        self,
        name: str,
        T_ee_obj: np.ndarray | None = None,
        *,
        T_hand_obj: np.ndarray | None = None,
        q_grasp: np.ndarray | None = None,
    ) -> Attachment:
        """Hold object ``name`` (see :meth:`attachment` for the grasp arguments): from now on its model
        moves with the hand in every check (not checked against the hand and fingers) and is no static
        obstacle. Replaces a previous attachment."""
        att = self.attachment(name, T_ee_obj, T_hand_obj=T_hand_obj, q_grasp=q_grasp)
        self._attachment = att
        return att

    def detach(self, q_release: np.ndarray | None = None) -> None:
        """Let go of the held object. With ``q_release`` (7,), it stays where the hand holds it at those
        joints (its model's new pose); without, it returns to its pose before it was attached."""
        att = self._attachment
        if att is None:
            return
        obj = self._objects[att.name]
        if q_release is not None:
            q = self._check_q("q_release", q_release)
            obj.T_world_obj = self.kinematics.hand_pose(q) @ att.T_hand_obj
        self._attachment = None
        self._reset_body(att.name)

    def _reset_body(self, name: str) -> None:
        obj = self._objects[name]
        pos, quat = pos_quat_xyzw_from_pose(obj.T_world_obj)
        p.resetBasePositionAndOrientation(obj.body_id, pos.tolist(), quat.tolist(), physicsClientId=self.client)

    # ----------------------------------------------------------------------------------------- inputs

    def _check_q(self, name: str, q: object) -> np.ndarray:
        a = np.asarray(q, dtype=float)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise InvalidInputError(name, f"array of shape {a.shape}", "7 finite arm joint angles (radians)")
        bad = np.flatnonzero((a < JOINT_LOWER - 1e-6) | (a > JOINT_UPPER + 1e-6))
        if len(bad):
            j = int(bad[0])
            raise InvalidInputError(
                f"{name}[{j}]",
                f"{a[j]:.4f} rad",
                f"a value in [{JOINT_LOWER[j]}, {JOINT_UPPER[j]}] (Panda joint limits)",
            )
        return np.clip(a, JOINT_LOWER, JOINT_UPPER)

    def _check_goals(self, q_goal: object) -> np.ndarray:
        a = np.asarray(q_goal, dtype=float)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 7 or len(a) == 0:
            raise InvalidInputError("q_goal", f"array of shape {np.shape(q_goal)}", "shape (7,) or (K, 7), K >= 1")
        return np.stack([self._check_q(f"q_goal[{i}]", g) for i, g in enumerate(a)])

    @staticmethod
    def _pose(name: str, T: object) -> np.ndarray:
        a = check_pose_array(name, T)
        if a.shape != (4, 4):
            raise InvalidInputError(name, f"array of shape {a.shape}", "one (4, 4) pose")
        return a

    def _query(self, attached: object, ignore: Iterable[str], margin: float) -> _Query:
        if isinstance(ignore, str):
            ignore = (ignore,)
        names = frozenset(ignore)
        valid = set(self._objects) | {TABLE}
        for n in sorted(names):
            if n not in valid:
                raise UnknownNameError("object to ignore", n, valid)
        if not (np.isfinite(margin) and -0.05 <= margin <= 0.2):
            raise InvalidInputError("margin", margin, "a distance in [-0.05, 0.2] metres")
        if attached is SCENE_ATTACHMENT:
            att = self._attachment
        elif attached is None or isinstance(attached, Attachment):
            att = attached
        else:
            raise InvalidInputError(
                "attached", type(attached).__name__, "an Attachment, None (empty hand) or SCENE_ATTACHMENT"
            )
        if att is not None:
            self._object(att.name)
        return _Query(self, att, names, margin)

    @contextlib.contextmanager
    def _querying(self, attached: object, ignore: Iterable[str], margin: float) -> Iterator[_Query]:
        query = self._query(attached, ignore, margin)
        try:
            yield query
        finally:
            if query.held is not None:
                self._reset_body(query.held[1])

    def _link_name(self, link: int) -> str:
        return self._link_names.get(link, f"link{link}")

    # ----------------------------------------------------------------------------------------- checks

    def is_valid(
        self, q: np.ndarray, *, attached: object = SCENE_ATTACHMENT, ignore: Iterable[str] = (), margin: float = 0.0
    ) -> bool:
        """Configuration ``q`` (7,) is collision-free (see the module docstring).

        Args:
            attached: the held object: an :class:`Attachment`, ``None`` for an empty hand, default the
                scene's (:meth:`attach`).
            ignore: object names (or ``"table"``) not checked.
            margin: a pair closer than this many metres counts as a collision.
        """
        qa = self._check_q("q", q)
        with self._querying(attached, ignore, margin) as query:
            return query.valid(qa)

    def collisions(
        self, q: np.ndarray, *, attached: object = SCENE_ATTACHMENT, ignore: Iterable[str] = (), margin: float = 0.0
    ) -> tuple[CollisionPair, ...]:
        """Every colliding pair at ``q`` (7,), deepest first (arguments as in :meth:`is_valid`)."""
        qa = self._check_q("q", q)
        with self._querying(attached, ignore, margin) as query:
            return tuple(query.collisions(qa))

    def first_collision(
        self,
        path: np.ndarray,
        *,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        resolution_rad: float = DEFAULT_RESOLUTION_RAD,
    ) -> tuple[np.ndarray, tuple[CollisionPair, ...]] | None:
        """The first colliding configuration (7,) of ``path`` (M, 7) interpolated every ``resolution_rad``
        (L2) and its pairs, or None when the whole path is collision-free."""
        dense = interpolate_path(_check_path("path", path), resolution_rad)
        for i, q in enumerate(dense):
            self._check_q(f"path (interpolated)[{i}]", q)
        with self._querying(attached, ignore, margin) as query:
            for q in dense:
                if not query.valid(q):
                    return q.copy(), tuple(query.collisions(q))
        return None

    def path_valid(self, path: np.ndarray, **kwargs: object) -> bool:
        """``path`` (M, 7) is collision-free when interpolated (arguments as in :meth:`first_collision`)."""
        return self.first_collision(path, **kwargs) is None  # type: ignore[arg-type]

    def straight_line(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        *,
        check: bool = True,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        resolution_rad: float = DEFAULT_RESOLUTION_RAD,
    ) -> MotionResult:
        """Linear joint interpolation instead of planning (the "o-mp" ablation).

        With ``check`` the line is collision-checked every ``resolution_rad`` (success False, naming the
        first collision, when it hits something); without, it is returned as is (success True)."""
        t0 = time.perf_counter()
        qs, qg = self._check_q("q_start", q_start), self._check_q("q_goal", q_goal)
        path = np.stack([qs, qg])
        if not check:
            return MotionResult(True, path, time.perf_counter() - t0, 0, "straight line (unchecked)", 0)
        with self._querying(attached, ignore, margin) as query:
            for q in interpolate_path(path, resolution_rad):
                if not query.valid(q):
                    msg = "straight line in collision " + _describe(query.collisions(q))
                    return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg)
            return MotionResult(True, path, time.perf_counter() - t0, query.n_checks, "straight line", 0)

    def straight_line_valid(self, q_start: np.ndarray, q_goal: np.ndarray, **kwargs: object) -> bool:
        """The joint-space line ``q_start`` -> ``q_goal`` is collision-free (see :meth:`straight_line`)."""
        return self.straight_line(q_start, q_goal, check=True, **kwargs).success  # type: ignore[arg-type]

    # ----------------------------------------------------------------------------------------- planning

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        *,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        timeout_s: float = 5.0,
        seed: int | None = 0,
        resolution_rad: float = DEFAULT_RESOLUTION_RAD,
        simplify: bool = True,
        try_straight_line: bool = True,
    ) -> MotionResult:
        """A collision-free joint path from ``q_start`` (7,) to ``q_goal`` (7,) or to any of several goals
        (K, 7) (tried in the given order by RRT-Connect's goal sampling).

        Args:
            attached, ignore, margin: as in :meth:`is_valid`.
            timeout_s: RRT-Connect's time budget (seconds); simplification runs to convergence after it.
            seed: seeds OMPL (the same seed and scene give the same path); None leaves OMPL unseeded.
            resolution_rad: the motion validator's step (L2 norm over the joints, radians).
            simplify: run OMPL's path simplifier on the RRT-Connect path.
            try_straight_line: return the joint-space line to the first valid goal if it is collision-free.

        Returns: a :class:`MotionResult` (never raises for "no path"; bad inputs raise
        ``InvalidInputError`` / ``UnknownNameError``).
        """
        t0 = time.perf_counter()
        qs = self._check_q("q_start", q_start)
        goals = self._check_goals(q_goal)
        if not (np.isfinite(timeout_s) and timeout_s > 0):
            raise InvalidInputError("timeout_s", timeout_s, "a time budget > 0 (seconds)")
        if not (np.isfinite(resolution_rad) and 1e-4 <= resolution_rad <= 0.5):
            raise InvalidInputError("resolution_rad", resolution_rad, "a step in [1e-4, 0.5] radians")
        timings: dict[str, float] = {}
        with self._querying(attached, ignore, margin) as query:

            def fail(msg: str) -> MotionResult:
                return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg, -1, timings)

            if not query.valid(qs):
                return fail("start in collision " + _describe(query.collisions(qs)))
            ok_goals = [i for i, g in enumerate(goals) if query.valid(g)]
            if not ok_goals:
                what = "goal" if len(goals) == 1 else f"all {len(goals)} goals"
                return fail(f"{what} in collision " + _describe(query.collisions(goals[0])))
            if try_straight_line:
                g = ok_goals[0]
                if query.motion_valid(qs, goals[g], resolution_rad):
                    path = np.stack([qs, goals[g]])
                    return MotionResult(
                        True, path, time.perf_counter() - t0, query.n_checks, "straight line", g, timings
                    )
            return self._plan_ompl(query, qs, goals, ok_goals, timeout_s, seed, resolution_rad, simplify, t0, timings)

    def _plan_ompl(
        self,
        query: _Query,
        qs: np.ndarray,
        goals: np.ndarray,
        ok_goals: list[int],
        timeout_s: float,
        seed: int | None,
        resolution_rad: float,
        simplify: bool,
        t0: float,
        timings: dict[str, float],
    ) -> MotionResult:
        def fail(msg: str) -> MotionResult:
            return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg, -1, timings)

        with _ompl_seeded(seed):
            space = ob.RealVectorStateSpace(7)
            bounds = ob.RealVectorBounds(7)
            for j in range(7):
                bounds.setLow(j, float(JOINT_LOWER[j]))
                bounds.setHigh(j, float(JOINT_UPPER[j]))
            space.setBounds(bounds)
            si = ob.SpaceInformation(space)
            valid = query.valid
            si.setStateValidityChecker(lambda s: valid([s[i] for i in range(7)]))
            si.setStateValidityCheckingResolution(resolution_rad / space.getMaximumExtent())
            si.setup()

            def state(q: np.ndarray) -> ob.State:
                s = space.allocState()
                for i in range(7):
                    s[i] = float(q[i])
                return s

            pdef = ob.ProblemDefinition(si)
            pdef.addStartState(state(qs))
            goal = ob.GoalStates(si)
            for g in ok_goals:
                goal.addState(state(goals[g]))
            pdef.setGoal(goal)
            planner = og.RRTConnect(si)
            planner.setProblemDefinition(pdef)
            planner.setup()
            t1 = time.perf_counter()
            status = planner.solve(float(timeout_s))
            timings["solve_s"] = time.perf_counter() - t1
            if not pdef.hasExactSolution():
                return fail(
                    f"RRTConnect found no path in {timeout_s:.2f} s ({status.asString()}, "
                    f"{query.n_checks} validity checks)"
                )
            path = pdef.getSolutionPath()
            raw = _states(path)
            candidates = [(raw, f"RRTConnect, {len(raw)} waypoints")]
            if simplify:
                t1 = time.perf_counter()
                candidates = _simplify(og.PathSimplifier(si), path) + candidates
                timings["simplify_s"] = time.perf_counter() - t1
        # Exact ends, joint limits respected; the most simplified candidate passing the dense re-check wins.
        t1 = time.perf_counter()
        step = resolution_rad * _FINAL_CHECK_FRACTION
        reached = int(np.argmin([np.linalg.norm(raw[-1] - goals[g]) for g in ok_goals]))
        g = ok_goals[reached]
        out, how = None, ""
        for k, (cand, how) in enumerate(candidates):
            cand = np.clip(cand, JOINT_LOWER, JOINT_UPPER)
            cand[0], cand[-1] = qs, goals[g]
            if query.path_valid(cand, step):
                out = cand
                if k > 0:
                    how += f" (more simplified paths failed the re-check at {step:.3f} rad)"
                break
        timings["check_s"] = time.perf_counter() - t1
        if out is None:
            return fail(f"RRTConnect path failed the final re-check at {step:.4f} rad")
        return MotionResult(True, out, time.perf_counter() - t0, query.n_checks, how, g, timings)

    def _iter_ik(
        self, T: np.ndarray, seed: np.ndarray, n_attempts: int, gen: np.random.Generator
    ) -> Iterator[np.ndarray]:
        sols: list[np.ndarray] = []
        for k in range(int(n_attempts)):
            start = seed if k == 0 else gen.uniform(JOINT_LOWER, JOINT_UPPER)
            res = self.kinematics.ik(T, start, n_random=0)
            if res.success and all(np.abs(res.q - s).max() > 0.05 for s in sols):
                sols.append(res.q)
                yield res.q

    def ik_candidates(
        self,
        T_world_ee: np.ndarray,
        q_seed: np.ndarray,
        *,
        n_attempts: int = 6,
        rng: np.random.Generator | int | None = 0,
    ) -> np.ndarray:
        """Distinct IK solutions (K, 7) for the TCP pose ``T_world_ee`` (4, 4), nearest to ``q_seed`` first
        (K = 0 when unreachable). The first attempt starts at ``q_seed``, the others at random
        configurations drawn from ``rng`` (each attempt also tries ``HOME_JOINTS``)."""
        T = self._pose("T_world_ee", T_world_ee)
        seed = self._check_q("q_seed", q_seed)
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        sols = list(self._iter_ik(T, seed, n_attempts, gen))
        if not sols:
            return np.zeros((0, 7))
        out = np.stack(sols)
        return out[np.argsort(np.linalg.norm(out - seed, axis=1), kind="stable")]

    def plan_to_pose(
        self,
        q_start: np.ndarray,
        T_world_ee_goal: np.ndarray,
        *,
        n_ik_attempts: int = 8,
        max_goals: int = 1,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        **plan_kwargs: object,
    ) -> MotionResult:
        """Plan from ``q_start`` (7,) to the TCP pose ``T_world_ee_goal`` (4, 4).

        IK attempts (the first from ``q_start``, the others from random starts seeded with
        ``plan_kwargs["seed"]``, at most ``n_ik_attempts``) run until ``max_goals`` distinct collision-free
        solutions are found; those, nearest to the start first, are the goals of :meth:`plan`
        (``goal_index`` indexes them). ``plan_kwargs`` go to :meth:`plan`; ``timings["ik_s"]`` is the IK time.
        """
        t0 = time.perf_counter()
        qs = self._check_q("q_start", q_start)
        T = self._pose("T_world_ee_goal", T_world_ee_goal)
        if int(max_goals) < 1:
            raise InvalidInputError("max_goals", max_goals, "a number of goals >= 1")
        seed = plan_kwargs.get("seed", 0)
        gen = np.random.default_rng(None if seed is None else int(seed))  # type: ignore[call-overload]
        n_found = 0
        with self._querying(attached, ignore, margin) as query:
            free: list[np.ndarray] = []
            first_hit: np.ndarray | None = None
            for q in self._iter_ik(T, qs, n_ik_attempts, gen):
                n_found += 1
                if query.valid(q):
                    free.append(q)
                    if len(free) >= int(max_goals):
                        break
                elif first_hit is None:
                    first_hit = q
            t_ik = time.perf_counter() - t0
            n_pre = query.n_checks
            if not free:
                if first_hit is None:
                    msg = f"no IK solution for the goal pose in {n_ik_attempts} attempts"
                else:
                    msg = f"all {n_found} IK solutions of the goal pose in collision " + _describe(
                        query.collisions(first_hit)
                    )
                return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg, -1, {"ik_s": t_ik})
        goals = np.stack(free)
        goals = goals[np.argsort(np.linalg.norm(goals - qs, axis=1), kind="stable")]
        res = self.plan(qs, goals, attached=attached, ignore=ignore, margin=margin, **plan_kwargs)  # type: ignore[arg-type]
        timings = {**res.timings, "ik_s": t_ik}
        return MotionResult(
            res.success,
            res.path,
            time.perf_counter() - t0,
            res.n_validity_checks + n_pre,
            res.message,
            res.goal_index,
            timings,
        )
