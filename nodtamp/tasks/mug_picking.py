"""MugPicking: pick up a mug of unseen shape from a random pose and hold it above the table."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from nodtamp.shapes import ShapeInstance, get_family
from nodtamp.tasks.task import PlacementRange, Task, offset_along_approach, reachable

__all__ = ["MugPicking", "mug_grasps_reachable"]

LIFT_M = 0.15
PREGRASP_M = 0.10


def mug_grasps_reachable(mug: ShapeInstance, T_world_mug: np.ndarray, frames: tuple[str, ...]) -> bool:
    """Grasp, pre-grasp (10 cm back along the approach) and lift (+15 cm) of each named grasp frame
    are within reach."""
    poses = []
    for f in frames:
        G = T_world_mug @ mug.frame(f)
        lift = G.copy()
        lift[2, 3] += LIFT_M
        poses += [G, offset_along_approach(G, PREGRASP_M), lift]
    return reachable(poses)


class MugPicking(Task):
    """Pick up the mug (by any grasp) and hold it >= 5 cm above the table.

    Reset range: mug x in [0.40, 0.62] m, y in [-0.22, 0.22] m, yaw in [45, 135] deg (the handle, the
    mug's +x, points to the robot's left, +-45 deg), only layouts where both the handle and the rim
    grasp are reachable.
    """

    name = "MugPicking"
    description = "pick up a mug of unseen shape and hold it above the table"
    roles = {"mug": "mug"}
    reset_ranges = {"mug": PlacementRange((0.40, 0.62), (-0.22, 0.22), (math.pi / 4, 3 * math.pi / 4))}

    def demo_instances(self) -> dict[str, ShapeInstance]:
        return {"mug": get_family("mug").demo_instance()}

    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        return [{"mug": m} for m in get_family("mug").test_instances()]

    def goal(self) -> tuple[tuple[str, ...], ...]:
        return (("holding", "mug"),)

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        return mug_grasps_reachable(instances["mug"], placements["mug"], ("handle_grasp", "rim_grasp"))
