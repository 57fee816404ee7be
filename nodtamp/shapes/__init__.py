"""Procedural object families: mugs, bowls, bins, cabinets and the ToolHang stand / frame / tool.

Every instance is a frozen dataclass (metres) with ``mesh()``, ``occupancy(points)``, ``frames()``,
``export_obj(dir)`` and ``collision_obj(cache_dir)``; every family has ``sample(rng)``,
``train_instances()``, ``test_instances()`` and ``demo_instance()``. ``FAMILIES`` maps category names to
families; ``get_family(name)`` looks one up. ``MeshObject`` is an object of any category from an OBJ / STL
file (no family).
"""

from __future__ import annotations

from nodtamp.errors import UnknownNameError
from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.bin import Bin, BinFamily
from nodtamp.shapes.bowl import Bowl, BowlFamily
from nodtamp.shapes.cabinet import Cabinet, CabinetFamily
from nodtamp.shapes.family import Family
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.hang_frame import HangFrame
from nodtamp.shapes.mesh_io import VHACD_PARAMS, default_cache_dir
from nodtamp.shapes.mesh_object import MESH_FORMATS, MeshObject
from nodtamp.shapes.mug import Mug, MugFamily, sample_mug
from nodtamp.shapes.stand import Stand
from nodtamp.shapes.tool import Tool
from nodtamp.shapes.toolhang import (
    FrameFamily,
    StandFamily,
    ToolFamily,
    ToolHangSet,
    demo_toolhang,
    sample_toolhang,
    toolhang_set,
)
from nodtamp.shapes.validation import validate_points

FAMILIES: dict[str, Family] = {
    "mug": MugFamily(),
    "bowl": BowlFamily(),
    "bin": BinFamily(),
    "cabinet": CabinetFamily(),
    "stand": StandFamily(),
    "frame": FrameFamily(),
    "tool": ToolFamily(),
}


def get_family(name: str) -> Family:
    """The family of category ``name``; raises UnknownNameError listing the valid categories."""
    try:
        return FAMILIES[name]
    except (KeyError, TypeError):  # TypeError: an unhashable name
        raise UnknownNameError("category", name, FAMILIES) from None


__all__ = [
    "FAMILIES",
    "MESH_FORMATS",
    "VHACD_PARAMS",
    "Bin",
    "BinFamily",
    "Bowl",
    "BowlFamily",
    "Cabinet",
    "CabinetFamily",
    "Family",
    "FrameFamily",
    "HangFrame",
    "MeshObject",
    "Mug",
    "MugFamily",
    "ShapeInstance",
    "Stand",
    "StandFamily",
    "Tool",
    "ToolFamily",
    "ToolHangSet",
    "default_cache_dir",
    "demo_toolhang",
    "get_family",
    "grasp_pose",
    "pose",
    "sample_mug",
    "sample_toolhang",
    "toolhang_set",
    "validate_points",
]
