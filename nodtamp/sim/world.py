"""A PyBullet world: floor, table and procedural objects, with the physics client id passed explicitly.

The client, the floor and the table (world frame, table extent, ``TABLE_HEIGHT``) come from
``nodtamp.sim.client.PhysicsClient``, which :class:`World` extends with named objects; every PyBullet
call names ``physicsClientId=self.client``, so several worlds live side by side in one process.

Objects are ``nodtamp.shapes`` instances: the visual shape is the exact mesh (``export_obj``), the
collision shape the cached convex decomposition (``collision_obj``: exact hulls for bins, cabinets,
stands, bowls, hook frames and tools, whose ring hole VHACD fills; VHACD for mugs and mesh files).
Masses come from the mesh volume (an open mesh's: its convex hull's) times a per-category density; the
inertial frame sits at the mesh's centre of mass (PyBullet reports body poses at that frame, so
:meth:`World.get_pose` converts back to the object frame of ``nodtamp.shapes``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from nodtamp.backend import check_pose_array
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, pos_quat_xyzw_from_pose, pose_from_pos_quat_xyzw
from nodtamp.shapes import ShapeInstance, default_cache_dir
from nodtamp.sim.client import PhysicsClient

__all__ = [
    "CATEGORY_DENSITY",
    "FIXED_CATEGORIES",
    "OBJECT_FRICTION",
    "SimObject",
    "World",
]

# High friction so a squeezed object is held by friction alone (rubber-padded fingers on ceramic ~ 1).
OBJECT_FRICTION = 1.0
# kg/m^3 of the solid material: ceramic mugs/bowls (~2000 for stoneware would make a 0.4 kg mug; 1500
# gives 0.2-0.35 kg, typical of the real mugs), plastic tools, aluminium-ish frame.
CATEGORY_DENSITY = {
    "mug": 1500.0,
    "bowl": 1500.0,
    "tool": 1200.0,
    "frame": 2000.0,
    "bin": 800.0,
    "cabinet": 600.0,
    "stand": 1500.0,
}
# Fixtures: static bodies (mass 0) in PyBullet, as the cabinet, bins and the ToolHang stand are in the
# benchmark (bolted or heavy); the manipulated objects are dynamic.
FIXED_CATEGORIES = frozenset({"cabinet", "bin", "stand"})
CATEGORY_RGBA = {
    "mug": (0.85, 0.45, 0.25, 1.0),
    "bowl": (0.9, 0.75, 0.3, 1.0),
    "bin": (0.3, 0.55, 0.8, 1.0),
    "cabinet": (0.55, 0.4, 0.3, 1.0),
    "stand": (0.45, 0.45, 0.5, 1.0),
    "frame": (0.75, 0.2, 0.2, 1.0),
    "tool": (0.25, 0.65, 0.35, 1.0),
}


@dataclass(frozen=True, eq=False)
class SimObject:
    """An object in a world.

    Fields:
        name: unique name in the world.
        instance: the procedural shape (ground truth: meshes and semantic frames).
        body_id: PyBullet body id (also its segmentation id).
        T_obj_com: (4, 4) inertial frame (centre of mass, object axes) in the object frame.
        fixed: static body (mass 0).
        mass: kg (0 when fixed).
    """

    name: str
    instance: ShapeInstance
    body_id: int
    T_obj_com: np.ndarray
    fixed: bool
    mass: float

    @property
    def category(self) -> str:
        return self.instance.category


class World(PhysicsClient):
    """One PyBullet physics client with a table, a floor and named objects.

    Args:
        gui: open the PyBullet GUI (only one GUI client per process) instead of ``p.DIRECT``.
        time_step: physics time step in seconds (default 1/240).
        solver_iterations: constraint solver iterations per step (more = stiffer contacts and grasps).
        mesh_cache_dir: where OBJ meshes and convex decompositions are cached
            (default ``nodtamp.shapes.default_cache_dir()``).

    The client, floor, table, lifetime (``close``, ``with``) and stepping (``step``, ``time_s``,
    ``saved_state``) are those of :class:`nodtamp.sim.client.PhysicsClient`.
    """

    def __init__(
        self,
        gui: bool = False,
        time_step: float = 1.0 / 240.0,
        solver_iterations: int = 150,
        mesh_cache_dir: str | os.PathLike[str] | None = None,
    ):
        super().__init__(gui=gui, time_step=time_step, solver_iterations=solver_iterations)
        self.mesh_cache_dir = Path(mesh_cache_dir) if mesh_cache_dir is not None else default_cache_dir()
        self.objects: dict[str, SimObject] = {}

    def __enter__(self) -> World:
        return self

    # ----------------------------------------------------------------------------------------- objects

    def add_object(
        self,
        instance: ShapeInstance,
        T_world_obj: np.ndarray,
        *,
        name: str | None = None,
        fixed: bool | None = None,
        mass: float | None = None,
        lateral_friction: float = OBJECT_FRICTION,
        rgba: tuple[float, float, float, float] | None = None,
    ) -> SimObject:
        """Load ``instance`` at ``T_world_obj`` (4, 4) and return its record.

        ``name`` defaults to ``instance.name``; ``fixed`` defaults to the category being a fixture
        (``FIXED_CATEGORIES``); ``mass`` (kg) defaults to mesh volume x ``CATEGORY_DENSITY``.
        """
        if not isinstance(instance, ShapeInstance):
            raise InvalidInputError("instance", type(instance).__name__, "a nodtamp.shapes ShapeInstance")
        name = name or instance.name
        if name in self.objects:
            raise InvalidInputError(
                "name", repr(name), f"a name not already in the world {sorted(self.objects)}"
            )
        T = check_pose_array("T_world_obj", T_world_obj)
        fixed = instance.category in FIXED_CATEGORIES if fixed is None else bool(fixed)
        mesh = instance.mesh()
        if not mesh.is_volume:
            # An open mesh (a MeshObject from a non-watertight file) bounds no volume: its convex hull gives
            # the mass, centre of mass and inertia instead.
            mesh = mesh.convex_hull
        density = CATEGORY_DENSITY.get(instance.category, 1000.0)
        if fixed:
            mass_kg, com = 0.0, np.zeros(3)
        else:
            mass_kg = float(mass) if mass is not None else float(mesh.volume * density)
            if not (np.isfinite(mass_kg) and mass_kg > 0):
                raise InvalidInputError("mass", mass, "a mass > 0 in kg")
            com = np.asarray(mesh.center_mass, dtype=float)
        c = self.client
        visual_path = instance.export_obj(self.mesh_cache_dir)
        collision_path = instance.collision_obj(self.mesh_cache_dir)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=str(collision_path), physicsClientId=c)
        vis = p.createVisualShape(
            p.GEOM_MESH,
            fileName=str(visual_path),
            rgbaColor=list(rgba or CATEGORY_RGBA.get(instance.category, (0.7, 0.7, 0.7, 1.0))),
            physicsClientId=c,
        )
        if col < 0 or vis < 0:
            raise RuntimeError(
                f"PyBullet could not load the meshes of {name!r} ({collision_path}, {visual_path})"
            )
        pos, quat = pos_quat_xyzw_from_pose(T)
        body = p.createMultiBody(
            baseMass=mass_kg,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=pos.tolist(),
            baseOrientation=quat.tolist(),
            baseInertialFramePosition=com.tolist(),
            physicsClientId=c,
        )
        dyn: dict[str, object] = dict(
            lateralFriction=lateral_friction,
            spinningFriction=0.002,
            rollingFriction=0.0001,
            restitution=0.0,
            # VHACD hulls already bulge ~1 mm beyond the mesh; Bullet's default 1 mm margin would add more.
            collisionMargin=0.0005,
            linearDamping=0.04,
            angularDamping=0.04,
        )
        if not fixed:
            # Principal moments of the solid about its centre of mass (object axes; the small products
            # of inertia of the handle are ignored), instead of PyBullet's bounding-box estimate.
            inertia = np.asarray(mesh.moment_inertia, dtype=float) * density
            if mass is not None:
                inertia *= mass_kg / float(mesh.volume * density)
            dyn["localInertiaDiagonal"] = np.maximum(np.diag(inertia), 1e-7).tolist()
        p.changeDynamics(body, -1, physicsClientId=c, **dyn)
        T_obj_com = np.eye(4)
        T_obj_com[:3, 3] = com
        obj = SimObject(name, instance, body, T_obj_com, fixed, mass_kg)
        self.objects[name] = obj
        self.set_pose(name, T)  # make the reported pose exact, whatever createMultiBody does with the COM
        return obj

    def remove_object(self, name: str) -> None:
        obj = self.object(name)
        p.removeBody(obj.body_id, physicsClientId=self.client)
        del self.objects[name]

    def object(self, name: str) -> SimObject:
        """The object called ``name``; raises UnknownNameError listing the objects in the world."""
        try:
            return self.objects[name]
        except KeyError:
            raise UnknownNameError("object", name, self.objects) from None

    def object_by_body(self, body_id: int) -> SimObject | None:
        for obj in self.objects.values():
            if obj.body_id == body_id:
                return obj
        return None

    def get_pose(self, name: str) -> np.ndarray:
        """Ground-truth ``T_world_obj`` (4, 4) of object ``name`` (its ``nodtamp.shapes`` object frame)."""
        obj = self.object(name)
        pos, quat = p.getBasePositionAndOrientation(obj.body_id, physicsClientId=self.client)
        T_world_com = pose_from_pos_quat_xyzw(np.array(pos), np.array(quat))
        return T_world_com @ invert_pose(obj.T_obj_com)

    def set_pose(self, name: str, T_world_obj: np.ndarray, zero_velocity: bool = True) -> None:
        """Teleport object ``name`` so its object frame is at ``T_world_obj`` (4, 4)."""
        obj = self.object(name)
        T_world_com = check_pose_array("T_world_obj", T_world_obj) @ obj.T_obj_com
        pos, quat = pos_quat_xyzw_from_pose(T_world_com)
        p.resetBasePositionAndOrientation(
            obj.body_id, pos.tolist(), quat.tolist(), physicsClientId=self.client
        )
        if zero_velocity:
            p.resetBaseVelocity(obj.body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.client)

    def velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(linear (3,) m/s of the centre of mass, angular (3,) rad/s), world frame."""
        lin, ang = p.getBaseVelocity(self.object(name).body_id, physicsClientId=self.client)
        return np.array(lin), np.array(ang)

    def object_poses(self) -> dict[str, np.ndarray]:
        """Ground-truth ``T_world_obj`` of every object, by name."""
        return {name: self.get_pose(name) for name in self.objects}

    def at_rest(self, name: str, lin_tol: float = 0.01, ang_tol: float = 0.1) -> bool:
        """Object speed below ``lin_tol`` m/s and ``ang_tol`` rad/s (fixed objects always are)."""
        if self.object(name).fixed:
            return True
        lin, ang = self.velocity(name)
        return bool(np.linalg.norm(lin) < lin_tol and np.linalg.norm(ang) < ang_tol)

    def settle(
        self, max_s: float = 2.0, min_s: float = 0.1, lin_tol: float = 0.005, ang_tol: float = 0.05
    ) -> bool:
        """Step until every dynamic object is at rest (checked every 0.05 s) or ``max_s`` passed.

        Returns True if everything came to rest."""
        check_every = max(1, round(0.05 / self.time_step))
        t = 0.0
        while t < max_s:
            self.step(check_every)
            t += check_every * self.time_step
            if t >= min_s and all(self.at_rest(n, lin_tol, ang_tol) for n in self.objects):
                return True
        return False

    # ----------------------------------------------------------------------------------------- contacts

    def contact_points(
        self, body_a: int, body_b: int | None = None, link_a: int | None = None, max_distance: float = 0.0
    ) -> list[tuple]:
        """PyBullet contact points of the last step between body_a (optionally one link) and body_b,
        keeping those with penetration distance <= ``max_distance`` (metres)."""
        kwargs: dict[str, int] = {"bodyA": body_a}
        if body_b is not None:
            kwargs["bodyB"] = body_b
        if link_a is not None:
            kwargs["linkIndexA"] = link_a
        return [c for c in p.getContactPoints(**kwargs, physicsClientId=self.client) if c[8] <= max_distance]

    def in_contact(self, name_a: str, name_b: str, max_distance: float = 0.001) -> bool:
        """Objects ``name_a`` and ``name_b`` (or ``"table"``/``"floor"``) touched in the last step."""
        return bool(self.contact_points(self._body(name_a), self._body(name_b), max_distance=max_distance))

    def _body(self, name: str) -> int:
        if name == "table":
            return self.table_id
        if name == "floor":
            return self.floor_id
        return self.object(name).body_id
