"""TableClear (two mugs into two bins) and TableClearHard (one mug into the cabinet, one into a bin)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from nodtamp.shapes import Bin, Cabinet, Mug, ShapeInstance, get_family
from nodtamp.tasks.mug_insertion import cabinet_insertion_reachable, handle_approach_clear
from nodtamp.tasks.mug_picking import mug_grasps_reachable
from nodtamp.tasks.task import PlacementRange, Task, reachable

__all__ = ["TableClear", "TableClearHard", "bin_drop_reachable"]

BIN_DROP_HEIGHT_M = 0.06  # the mug's base this far above the bin rim when it is let go


def bin_drop_reachable(mug: Mug, b: Bin, T_world_bin: np.ndarray) -> bool:
    """A top-down rim grasp over the bin's centre, the mug's base above the rim, is reachable."""
    T = T_world_bin.copy()
    T[2, 3] += b.size_z + BIN_DROP_HEIGHT_M
    return reachable([T @ mug.frame("rim_grasp")])


_MUG_YAW = (math.pi / 4, 3 * math.pi / 4)


class TableClear(Task):
    """Put ``mug_0`` into ``bin_0`` and ``mug_1`` into ``bin_1`` (re-using single pick-and-place skills).

    Reset ranges: bin_0 x in [0.56, 0.68], y in [0.17, 0.30] m; bin_1 the same at y in [-0.30, -0.17] m (yaw
    +-17 deg); the mugs x in [0.33, 0.48], y in [-0.18, 0.18] m, yaw in [45, 135] deg.
    """

    name = "TableClear"
    description = "put two mugs of unseen shapes into two bins"
    roles = {"bin_0": "bin", "bin_1": "bin", "mug_0": "mug", "mug_1": "mug"}
    reset_ranges = {
        "bin_0": PlacementRange((0.56, 0.68), (0.17, 0.30), (-0.3, 0.3)),
        "bin_1": PlacementRange((0.56, 0.68), (-0.30, -0.17), (-0.3, 0.3)),
        "mug_0": PlacementRange((0.33, 0.48), (-0.18, 0.18), _MUG_YAW),
        "mug_1": PlacementRange((0.33, 0.48), (-0.18, 0.18), _MUG_YAW),
    }

    def demo_instances(self) -> dict[str, ShapeInstance]:
        mug, b = get_family("mug").demo_instance(), get_family("bin").demo_instance()
        return {"bin_0": b, "bin_1": b, "mug_0": mug, "mug_1": mug}

    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        mugs, bins = get_family("mug").test_instances(), get_family("bin").test_instances()
        n = len(mugs)
        return [
            {"bin_0": bins[i], "bin_1": bins[(i + 4) % n], "mug_0": mugs[i], "mug_1": mugs[(i + 3) % n]}
            for i in range(n)
        ]

    def goal(self) -> tuple[tuple[str, ...], ...]:
        return (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1"))

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        ok = True
        for m, b in (("mug_0", "bin_0"), ("mug_1", "bin_1")):
            mug, bn = instances[m], instances[b]
            assert isinstance(mug, Mug) and isinstance(bn, Bin)
            ok = ok and mug_grasps_reachable(mug, placements[m], ("rim_grasp",))
            ok = ok and bin_drop_reachable(mug, bn, placements[b])
        return ok


class TableClearHard(Task):
    """Stow ``mug_0`` into the cabinet (needs a handle grasp: a rim grasp collides with the cabinet top,
    whose interior is the mug's height + 1.5 cm) and put ``mug_1`` into the bin.

    Reset ranges: cabinet x in [0.63, 0.73], y in [0.14, 0.28] m, yaw +-22.5 deg (opening facing the robot);
    bin x in [0.56, 0.68], y in [-0.30, -0.17] m; mug_0 x in [0.42, 0.52], y in [-0.16, 0.10] m, yaw in
    [60, 120] deg (handle to the left); mug_1 x in [0.33, 0.48], y in [-0.16, 0.12] m, yaw in [45, 135] deg;
    only layouts where the grasps, the insertion and the drop are reachable and the handle's approach is clear of
    the cabinet.
    """

    name = "TableClearHard"
    description = "stow one mug into the side-opening cabinet and put another into the bin"
    roles = {"cabinet": "cabinet", "bin": "bin", "mug_0": "mug", "mug_1": "mug"}
    dependents = {"mug_0": ("cabinet",)}
    reset_ranges = {
        "cabinet": PlacementRange((0.63, 0.73), (0.14, 0.28), (-math.pi / 8, math.pi / 8)),
        "bin": PlacementRange((0.56, 0.68), (-0.30, -0.17), (-0.3, 0.3)),
        "mug_0": PlacementRange((0.42, 0.52), (-0.16, 0.10), (math.pi / 3, 2 * math.pi / 3)),
        "mug_1": PlacementRange((0.33, 0.48), (-0.16, 0.12), _MUG_YAW),
    }

    def demo_instances(self) -> dict[str, ShapeInstance]:
        mug = get_family("mug").demo_instance()
        return {
            "cabinet": get_family("cabinet").demo_instance(),
            "bin": get_family("bin").demo_instance(),
            "mug_0": mug,
            "mug_1": mug,
        }

    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        mugs, cabs = get_family("mug").test_instances(), get_family("cabinet").test_instances()
        bins = get_family("bin").test_instances()
        n = len(mugs)
        return [
            {"cabinet": cabs[i], "bin": bins[i], "mug_0": mugs[i], "mug_1": mugs[(i + 3) % n]}
            for i in range(n)
        ]

    def complete_instances(self, given: Mapping[str, ShapeInstance]) -> dict[str, ShapeInstance]:
        out = dict(given)
        if "cabinet" not in out and isinstance(out.get("mug_0"), Mug):
            out["cabinet"] = Cabinet.for_mug(out["mug_0"])  # type: ignore[arg-type]
        return super().complete_instances(out)

    def goal(self) -> tuple[tuple[str, ...], ...]:
        return (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"))

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        m0, m1, cab, bn = (instances[k] for k in ("mug_0", "mug_1", "cabinet", "bin"))
        assert (
            isinstance(m0, Mug) and isinstance(m1, Mug) and isinstance(cab, Cabinet) and isinstance(bn, Bin)
        )
        return (
            mug_grasps_reachable(m0, placements["mug_0"], ("handle_grasp",))
            and handle_approach_clear(m0, placements["mug_0"], cab, placements["cabinet"])
            and cabinet_insertion_reachable(m0, cab, placements["cabinet"])
            and mug_grasps_reachable(m1, placements["mug_1"], ("rim_grasp",))
            and bin_drop_reachable(m1, bn, placements["bin"])
        )
