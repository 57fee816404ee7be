"""The motion-planning package (nodtamp.planning.motion): its public API and its imports (no ground truth,
no simulator world). The modules are tested in test_records/test_obstacles/test_rrt/test_timing/test_scene."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from nodtamp.planning import motion

GROUND_TRUTH = (
    "nodtamp.tasks",
    "nodtamp.shapes",
    "nodtamp.bench",
    "nodtamp.sim.world",
    "nodtamp.sim.backend",
    "nodtamp.sim.recorder",
    "nodtamp.sim.video",
    "nodtamp.sim.controller",
    "nodtamp.sim.grasp",
)


def _imports(path: Path) -> set[str]:
    """Every module a file imports, function-local imports included."""
    imported = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
            imported.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    return imported


def test_planner_reads_no_ground_truth():
    files = sorted(Path(motion.__file__).parent.glob("*.py"))
    assert {f.stem for f in files} >= {"__init__", "obstacles", "records", "rrt", "scene", "timing"}
    for f in files:
        imported = _imports(f)
        assert not any(m.startswith(("nodtamp.tasks", "nodtamp.shapes")) for m in imported), (f.name, imported)
        assert not any(m.startswith(GROUND_TRUTH) for m in imported), (f.name, imported)
        assert "nodtamp.sim" not in imported, f.name  # the package, whose __init__ loads the world
        assert len(f.read_text().splitlines()) <= 410, f.name
    # The planner knows no scene.
    assert not any(m.startswith("nodtamp.planning.motion.scene") for m in _imports(Path(motion.rrt.__file__)))


def test_importing_the_package_loads_no_simulator_world():
    code = (
        "import sys\n"
        "import nodtamp.planning.motion\n"
        "print('\\n'.join(m for m in sys.modules if m.startswith('nodtamp')))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = set(r.stdout.split())
    assert not [m for m in loaded if m.startswith(GROUND_TRUTH)], sorted(loaded)


def test_the_public_api():
    for name in (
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
    ):
        assert name in motion.__all__ and hasattr(motion, name), name
    assert repr(motion.SCENE_ATTACHMENT) == "SCENE_ATTACHMENT"
