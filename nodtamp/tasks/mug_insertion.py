"""MugInsertion: stow a mug of unseen shape into a tight cabinet with a side opening."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from nodtamp.geometry import make_pose, rot_z
from nodtamp.shapes import Cabinet, Mug, ShapeInstance, get_family
from nodtamp.tasks.mug_picking import mug_grasps_reachable
from nodtamp.tasks.task import PlacementRange, Task, hand_clear_of_box, offset_along_approach, reachable

__all__ = [
    "MugInsertion",
    "cabinet_insertion_reachable",
    "handle_approach_clear",
    "mug_cabinet_pose",
    "mug_cabinet_preinsert_offset",
]

# The handle's outer edge stays this far inside the opening plane.
HANDLE_INSIDE_M = 0.003
# Before pushing in, the whole mug is this far outside the opening, and this far above its goal height.
PREINSERT_CLEARANCE_M = 0.03
PREINSERT_LIFT_M = 0.01


def mug_cabinet_pose(mug: Mug, cabinet: Cabinet, T_world_cabinet: np.ndarray) -> np.ndarray:
    """Ground-truth goal ``T_world_mug`` (4, 4) of a stowed mug: upright on the cabinet's inner floor, handle
    pointing out of the opening (cabinet -x), pushed in until the handle is 3 mm inside the opening.

    The mug stands in front of the interior's centre so a hand holding the handle stays outside the
    cabinet (its palm would hit the top slab's front edge otherwise).
    """
    x_open = -float(cabinet.outer_size[0]) / 2
    T_cab_mug = make_pose(rot_z(math.pi), [x_open + mug.handle_reach + HANDLE_INSIDE_M, 0.0, cabinet.wall])
    return T_world_cabinet @ T_cab_mug


def mug_cabinet_preinsert_offset(mug: Mug, cabinet: Cabinet) -> np.ndarray:
    """(3,) offset in the cabinet frame from the stowed pose to the pre-insertion pose (all of the mug in
    front of the opening, 1 cm higher)."""
    travel = mug.handle_reach + HANDLE_INSIDE_M + float(mug.top_radius) + PREINSERT_CLEARANCE_M
    return np.array([-travel, 0.0, PREINSERT_LIFT_M])


def cabinet_insertion_reachable(mug: Mug, cabinet: Cabinet, T_world_cabinet: np.ndarray) -> bool:
    """The handle grasp of the stowed mug and of its pre-insertion pose are reachable."""
    T_goal = mug_cabinet_pose(mug, cabinet, T_world_cabinet)
    pre = T_goal.copy()
    pre[:3, 3] += T_world_cabinet[:3, :3] @ mug_cabinet_preinsert_offset(mug, cabinet)
    G = mug.frame("handle_grasp")
    return reachable([T_goal @ G, pre @ G])


def handle_approach_clear(mug: Mug, T_world_mug: np.ndarray, cabinet: Cabinet, T_world_cabinet: np.ndarray) -> bool:
    """The hand at the handle grasp and 5 / 10 cm back along its approach stays clear of the cabinet's
    outer box (a handle pointing at the cabinet leaves no room for the demonstrated approach)."""
    G = T_world_mug @ mug.frame("handle_grasp")
    sx, sy, sz = (float(v) for v in cabinet.outer_size)
    box = ((-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, sz))
    return hand_clear_of_box([G, offset_along_approach(G, 0.05), offset_along_approach(G, 0.10)], T_world_cabinet, box)


class MugInsertion(Task):
    """Insert the mug into the cabinet made for it (interior = mug height + 1.5 cm: only a handle grasp
    fits through the side opening).

    Reset ranges: cabinet x in [0.63, 0.73], y in [0.12, 0.28] m, yaw in [-22.5, 22.5] deg (opening facing
    the robot); mug x in [0.42, 0.58], y in [-0.28, -0.02] m, yaw in [60, 120] deg (handle to the left);
    only layouts where the handle grasp and the insertion are reachable and the handle's approach is clear of
    the cabinet. Success: the cup inside the
    interior, upright, released, at rest.
    """

    name = "MugInsertion"
    description = "insert a mug of unseen shape into a tight cabinet through its side opening"
    roles = {"mug": "mug", "cabinet": "cabinet"}
    dependents = {"mug": ("cabinet",)}
    placement_order = ("cabinet", "mug")
    reset_ranges = {
        "cabinet": PlacementRange((0.63, 0.73), (0.12, 0.28), (-math.pi / 8, math.pi / 8)),
        "mug": PlacementRange((0.42, 0.58), (-0.28, -0.02), (math.pi / 3, 2 * math.pi / 3)),
    }

    def demo_instances(self) -> dict[str, ShapeInstance]:
        return {"mug": get_family("mug").demo_instance(), "cabinet": get_family("cabinet").demo_instance()}

    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        mugs, cabs = get_family("mug").test_instances(), get_family("cabinet").test_instances()
        return [{"mug": m, "cabinet": c} for m, c in zip(mugs, cabs, strict=True)]

    def complete_instances(self, given: Mapping[str, ShapeInstance]) -> dict[str, ShapeInstance]:
        out = dict(given)
        if "cabinet" not in out and isinstance(out.get("mug"), Mug):
            out["cabinet"] = Cabinet.for_mug(out["mug"])  # type: ignore[arg-type]
        return super().complete_instances(out)

    def goal(self) -> tuple[tuple[str, ...], ...]:
        return (("in", "mug", "cabinet"),)

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        mug, cab = instances["mug"], instances["cabinet"]
        assert isinstance(mug, Mug) and isinstance(cab, Cabinet)
        return (
            mug_grasps_reachable(mug, placements["mug"], ("handle_grasp",))
            and handle_approach_clear(mug, placements["mug"], cab, placements["cabinet"])
            and cabinet_insertion_reachable(mug, cab, placements["cabinet"])
        )
