"""Benchmark tasks: scenes, reset ranges, held-out instances and ground-truth success predicates.

``TASKS`` maps task names to task classes; ``get_task(name)`` returns an instance. ``make_scene(problem,
seed)`` / ``make_backend(problem, seed)`` build a parsed problem's scene (from its scene spec) and a
simulated backend on it. Ground truth (meshes, poses, semantic frames) lives here and in
``nodtamp.shapes`` only; planning must not import this package.
"""

from __future__ import annotations

from nodtamp.tasks.mug_insertion import MugInsertion
from nodtamp.tasks.mug_picking import MugPicking
from nodtamp.tasks.registry import TASKS, get_task
from nodtamp.tasks.scene import GoalAtom, ObjectPlacement, Scene, instance_from_dict, instance_to_dict
from nodtamp.tasks.spec import make_backend, make_scene
from nodtamp.tasks.table_clear import TableClear, TableClearHard
from nodtamp.tasks.task import PlacementRange, Task, evaluate_atom
from nodtamp.tasks.tool_hang import ToolHang

__all__ = [
    "TASKS",
    "GoalAtom",
    "MugInsertion",
    "MugPicking",
    "ObjectPlacement",
    "PlacementRange",
    "Scene",
    "TableClear",
    "TableClearHard",
    "Task",
    "ToolHang",
    "evaluate_atom",
    "get_task",
    "instance_from_dict",
    "instance_to_dict",
    "make_backend",
    "make_scene",
]
