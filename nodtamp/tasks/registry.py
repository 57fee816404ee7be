"""The benchmark task registry: ``TASKS`` (name -> task class) and ``get_task(name)``."""

from __future__ import annotations

from nodtamp.errors import UnknownNameError
from nodtamp.tasks.mug_insertion import MugInsertion
from nodtamp.tasks.mug_picking import MugPicking
from nodtamp.tasks.table_clear import TableClear, TableClearHard
from nodtamp.tasks.task import Task
from nodtamp.tasks.tool_hang import ToolHang

__all__ = ["TASKS", "get_task"]

TASKS: dict[str, type[Task]] = {
    cls.name: cls for cls in (MugPicking, MugInsertion, TableClear, TableClearHard, ToolHang)
}


def get_task(name: str) -> Task:
    """A task by name; raises UnknownNameError listing the valid task names."""
    try:
        return TASKS[name]()
    except (KeyError, TypeError):
        raise UnknownNameError("task", name, TASKS) from None
