"""Scene records: which objects stand where (ground truth), their goal, and JSON round trips.

A :class:`Scene` is what a task's ``make_scene`` returns and what a demo file stores as its layout: the
object instances (procedural parameters), their world poses, and the goal as relation atoms such as
``("in", "mug", "cabinet")``. :meth:`Scene.build` loads it into a ``nodtamp.sim.World``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nodtamp.backend import check_pose_array
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import pos_quat_xyzw_from_pose, pose_from_pos_quat_xyzw
from nodtamp.shapes import Bin, Bowl, Cabinet, HangFrame, MeshObject, Mug, ShapeInstance, Stand, Tool

__all__ = ["SHAPE_CLASSES", "GoalAtom", "ObjectPlacement", "Scene", "instance_from_dict", "instance_to_dict"]

SHAPE_CLASSES: dict[str, type[ShapeInstance]] = {
    "mug": Mug,
    "bowl": Bowl,
    "bin": Bin,
    "cabinet": Cabinet,
    "stand": Stand,
    "frame": HangFrame,
    "tool": Tool,
}

GoalAtom = tuple[str, ...]
"""A goal relation: ``("in", obj, container)``, ``("on", obj, support)`` or ``("holding", obj)``."""


def instance_to_dict(instance: ShapeInstance) -> dict[str, Any]:
    """JSON-able description of an instance: category, name and parameters (metres), or for a
    ``MeshObject`` category, name, ``mesh`` (its file's path) and ``scale``."""
    if isinstance(instance, MeshObject):
        return {"category": instance.category, "name": instance.name, "mesh": instance.path, "scale": instance.scale}
    return {
        "category": instance.category,
        "name": instance.name,
        "params": {k: float(v) for k, v in instance.params().items()},
    }


def instance_from_dict(d: Mapping[str, Any]) -> ShapeInstance:
    """Inverse of :func:`instance_to_dict` (a dict with ``mesh`` is a ``MeshObject`` of any category)."""
    category = d.get("category")
    if "mesh" in d:
        return MeshObject(
            str(d["mesh"]), d.get("scale", 1.0), mesh_category=str(category or ""), name=str(d.get("name", ""))
        )
    if category not in SHAPE_CLASSES:
        raise UnknownNameError("category", category, SHAPE_CLASSES)
    return SHAPE_CLASSES[category](**dict(d["params"]), name=str(d.get("name", "")))


@dataclass(frozen=True, eq=False)
class ObjectPlacement:
    """One object of a scene: ``name`` (unique in the scene), ``instance``, initial ``T_world_obj`` (4, 4)
    and ``fixed`` (static body; None = the category's default, see ``nodtamp.sim.world.FIXED_CATEGORIES``)."""

    name: str
    instance: ShapeInstance
    T_world_obj: np.ndarray
    fixed: bool | None = None

    def __post_init__(self) -> None:
        T = check_pose_array(f"T_world_obj of {self.name!r}", self.T_world_obj)
        if T.shape != (4, 4):
            raise InvalidInputError(f"T_world_obj of {self.name!r}", f"shape {T.shape}", "one (4, 4) pose")
        object.__setattr__(self, "T_world_obj", T.copy())

    @property
    def category(self) -> str:
        return self.instance.category

    def to_dict(self) -> dict[str, Any]:
        pos, quat = pos_quat_xyzw_from_pose(self.T_world_obj)
        return {
            "name": self.name,
            "instance": instance_to_dict(self.instance),
            "position": pos.tolist(),
            "quat_xyzw": quat.tolist(),
            "fixed": self.fixed,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ObjectPlacement:
        T = pose_from_pos_quat_xyzw(np.asarray(d["position"], float), np.asarray(d["quat_xyzw"], float))
        return cls(str(d["name"]), instance_from_dict(d["instance"]), T, d.get("fixed"))


@dataclass(frozen=True, eq=False)
class Scene:
    """A task instance: objects with initial poses and the goal.

    Fields:
        task: task name (``nodtamp.tasks.TASKS`` key).
        seed: the seed that generated the layout.
        objects: the placements.
        goal: goal atoms over object names.
        settle_s: seconds of physics to let the objects come to rest after loading.
    """

    task: str
    seed: int
    objects: tuple[ObjectPlacement, ...]
    goal: tuple[GoalAtom, ...] = ()
    settle_s: float = 0.5
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise InvalidInputError("Scene.objects", names, "objects with unique names")
        for atom in self.goal:
            for name in atom[1:]:
                if name not in names:
                    raise UnknownNameError("goal object", name, names)
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "goal", tuple(tuple(a) for a in self.goal))

    def object(self, name: str) -> ObjectPlacement:
        for o in self.objects:
            if o.name == name:
                return o
        raise UnknownNameError("object", name, [o.name for o in self.objects])

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.objects]

    def with_poses(self, poses: Mapping[str, np.ndarray]) -> Scene:
        """The same scene with some initial poses replaced (e.g. the settled ones)."""
        objs = tuple(
            dataclasses.replace(o, T_world_obj=np.asarray(poses.get(o.name, o.T_world_obj)))
            for o in self.objects
        )
        return dataclasses.replace(self, objects=objs)

    def build(self, world: Any, settle: bool = True) -> None:
        """Add every object to ``world`` (a ``nodtamp.sim.World``) and let them settle ``settle_s``."""
        for o in self.objects:
            world.add_object(o.instance, o.T_world_obj, name=o.name, fixed=o.fixed)
        if settle and self.settle_s > 0:
            world.settle(max_s=self.settle_s, min_s=min(0.1, self.settle_s))

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "seed": self.seed,
            "objects": [o.to_dict() for o in self.objects],
            "goal": [list(a) for a in self.goal],
            "settle_s": self.settle_s,
            "meta": dict(self.meta),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scene:
        return cls(
            str(d["task"]),
            int(d["seed"]),
            tuple(ObjectPlacement.from_dict(o) for o in d["objects"]),
            tuple(tuple(a) for a in d.get("goal", ())),
            float(d.get("settle_s", 0.5)),
            dict(d.get("meta", {})),
        )
