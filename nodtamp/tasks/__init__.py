"""Benchmark tasks: scenes, reset ranges, held-out instances and ground-truth success predicates.

``TASKS`` maps task names to task classes; ``get_task(name)`` returns an instance. Ground truth (meshes,
poses, semantic frames) lives here and in ``nodtamp.shapes`` only; planning must not import this package.
"""

from __future__ import annotations

from nodtamp.errors import UnknownNameError
from nodtamp.tasks.mug_insertion import MugInsertion
from nodtamp.tasks.mug_picking import MugPicking
from nodtamp.tasks.scene import GoalAtom, ObjectPlacement, Scene, instance_from_dict, instance_to_dict
from nodtamp.tasks.table_clear import TableClear, TableClearHard
from nodtamp.tasks.task import PlacementRange, Task, evaluate_atom
from nodtamp.tasks.tool_hang import ToolHang

TASKS: dict[str, type[Task]] = {
    cls.name: cls for cls in (MugPicking, MugInsertion, TableClear, TableClearHard, ToolHang)
}


def get_task(name: str) -> Task:
    """A task by name; raises UnknownNameError listing the valid task names."""
    try:
        return TASKS[name]()
    except (KeyError, TypeError):
        raise UnknownNameError("task", name, TASKS) from None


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
]
