"""The collision world of motion planning: a PyBullet client with the Panda and obstacles from point clouds.

Planning scene
    :class:`CollisionScene` owns its own PyBullet ``DIRECT`` client (a bare
    ``nodtamp.sim.client.PhysicsClient``: the floor plane and the table box, whose top is the plane
    z = 0 -- robot workspace knowledge, not perception) with a Panda model at ``T_world_base`` and one
    static obstacle body per perceived object (``nodtamp.planning.motion.obstacles``). It never reads
    ground-truth meshes or poses: the only inputs are ``nodtamp.perception.PointCloud``s (world-frame
    points), the robot's joint state and gripper width.

Validity (:meth:`CollisionScene.is_valid`)
    As in ``nodtamp.planning.motion.collision``. Names in ``ignore`` (objects or ``"table"``) are not
    checked. A held object is removed from the static obstacles: the one of the query (``attached=``)
    and the one the scene holds (:meth:`CollisionScene.attach`), also when a query overrides it with
    ``attached=None``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import pybullet as p

from nodtamp.backend import Observation, check_pose_array
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, pos_quat_xyzw_from_pose
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.planning.motion.collision import CollisionChecker, HeldBody
from nodtamp.planning.motion.obstacles import DEFAULT_VOXEL_M, TABLE, ObstacleModel, _load_box_body, voxel_boxes
from nodtamp.planning.motion.records import (
    DEFAULT_RESOLUTION_RAD,
    SCENE_ATTACHMENT,
    Attachment,
    CollisionPair,
    _check_path,
    interpolate_path,
)
from nodtamp.sim.client import PhysicsClient
from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER, T_HAND_TCP
from nodtamp.sim.robot import FINGER_JOINTS, FINGER_MAX_OPENING, PandaRobot

__all__ = ["CollisionScene"]

_Scene = TypeVar("_Scene", bound="CollisionScene")


@dataclass(eq=False)
class _SceneObject:
    model: ObstacleModel
    body_id: int
    T_world_obj: np.ndarray


class CollisionScene:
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

    The scene owns its physics client (:attr:`client`, a bare :class:`nodtamp.sim.client.PhysicsClient`
    :attr:`physics`: floor and table, no simulator objects); close it with :meth:`close` or a ``with``
    block. Motion queries are those of the subclass :class:`nodtamp.planning.motion.scene.PlanningScene`.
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
        self.physics = PhysicsClient(gui=gui)
        self.client = self.physics.client
        self._gui = gui
        try:
            self.robot = PandaRobot(self.physics, T_world_base)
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
            self.physics.close()
            raise

    @classmethod
    def from_observation(
        cls: type[_Scene],
        observation: Observation,
        *,
        n_points: int = 6000,
        noise_sigma_m: float = 0.0,
        rng: np.random.Generator | int | None = 0,
        **kwargs: object,
    ) -> _Scene:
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
        self.physics.close()

    def __enter__(self: _Scene) -> _Scene:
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
        return self.physics.table_id if name == TABLE else self._object(name).body_id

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

    @staticmethod
    def _pose(name: str, T: object) -> np.ndarray:
        a = check_pose_array(name, T)
        if a.shape != (4, 4):
            raise InvalidInputError(name, f"array of shape {a.shape}", "one (4, 4) pose")
        return a

    def _query(self, attached: object, ignore: Iterable[str], margin: float) -> CollisionChecker:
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
        # Neither the object held in this query nor the one the scene holds (attach()) is a static obstacle.
        in_hand = {a.name for a in (att, self._attachment) if a is not None}
        static: list[tuple[int, str]] = []
        if TABLE not in names:
            static.append((self.physics.table_id, TABLE))
        for name, obj in self._objects.items():
            if name not in in_hand and name not in names:
                static.append((obj.body_id, name))
        held: HeldBody | None = None
        if att is not None and att.name not in names:
            pos, quat = pos_quat_xyzw_from_pose(att.T_hand_obj)
            held = (self._objects[att.name].body_id, att.name, pos.tolist(), quat.tolist())
        return CollisionChecker(
            self.client,
            self.robot.body_id,
            self.physics.table_id,
            static,
            held,
            self._self_pairs,
            self._link_name,
            margin,
        )

    @contextlib.contextmanager
    def _querying(self, attached: object, ignore: Iterable[str], margin: float) -> Iterator[CollisionChecker]:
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
