"""The benches find this checkout's problems and demos from any working directory."""

from __future__ import annotations

import pytest

from nodtamp.bench.paths import DEMO_DIR, PROBLEMS_DIR, bench_problem
from nodtamp.errors import UnknownNameError


def test_problems_and_demos_resolve_from_another_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for task in ("TableClearHard", "ToolHang", "MugInsertion"):
        path = bench_problem(task)
        assert path.is_absolute() and path.exists() and path.parent == PROBLEMS_DIR
    assert (DEMO_DIR / "tool_hang.npz").exists() and DEMO_DIR.is_absolute()
    assert bench_problem(PROBLEMS_DIR / "tool_hang.pddl") == PROBLEMS_DIR / "tool_hang.pddl"
    with pytest.raises(UnknownNameError, match="task.*TableClearHard"):
        bench_problem("TableClearHardest")
