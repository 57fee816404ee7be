"""The perception package: its public API and its layer (no tasks, ground truth, simulator or rendering)."""

from __future__ import annotations

import ast
from pathlib import Path

import nodtamp.perception as perception


def test_package_exports_its_api():
    from nodtamp.perception import clouds, registration

    for name in perception.__all__:
        assert getattr(perception, name) is (getattr(clouds, name, None) or getattr(registration, name)), name
    assert set(perception.__all__) == set(clouds.__all__) | set(registration.__all__)


def _imported_modules(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` names in ``path``, function-local ones included."""
    tree = ast.parse(path.read_text())
    return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }


def test_perception_does_not_know_tasks_or_ground_truth():
    files = sorted(Path(perception.__file__).parent.glob("*.py"))
    assert {f.name for f in files} >= {"__init__.py", "clouds.py", "registration.py"}
    for f in files:
        imported = _imported_modules(f)
        assert not any(m.startswith(("nodtamp.tasks", "nodtamp.shapes", "nodtamp.sim")) for m in imported), f
        assert not any(m.split(".")[0] == "pybullet" for m in imported), f  # nothing here renders
