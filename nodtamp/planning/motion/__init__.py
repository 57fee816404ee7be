"""Motion planning between skill segments: OMPL RRT-Connect in the Panda's joint space, collision-checked
in a PyBullet *planning scene* built from perceived point clouds only.

NOD-TAMP adapts the contact-rich parts of demonstrations (skill segments) to the scene; the free-space
motions joining them (transit with an empty hand, transfer with a held object) are planned here.

Modules, one concept each (imports go downwards):

* ``records``: :class:`MotionResult`, :class:`Attachment`, :class:`CollisionPair`, ``SCENE_ATTACHMENT``,
  joint paths (:func:`interpolate_path`);
* ``obstacles``: point clouds -> voxel boxes -> PyBullet bodies (:func:`voxel_boxes`,
  :class:`ObstacleModel`, the table);
* ``rrt``: OMPL RRT-Connect and path simplification over plain callables (no simulator);
* ``collision``: the collision checks of one query (robot, held object, obstacles, self-collision);
* ``collision_scene``: the planning scene's PyBullet client with the Panda, obstacles and attachment;
* ``scene``: :class:`PlanningScene`, its motion queries (straight lines, plans, IK goals);
* ``timing``: :func:`to_joint_path`, time parametrisation for the backend's controller.

The planning path reads no ground truth: it imports neither the simulator's world nor tasks or shapes.
"""

from __future__ import annotations

from nodtamp.planning.motion.obstacles import DEFAULT_VOXEL_M, TABLE, ObstacleModel, voxel_boxes
from nodtamp.planning.motion.records import (
    DEFAULT_RESOLUTION_RAD,
    SCENE_ATTACHMENT,
    Attachment,
    CollisionPair,
    MotionResult,
    interpolate_path,
)
from nodtamp.planning.motion.scene import PlanningScene
from nodtamp.planning.motion.timing import to_joint_path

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
