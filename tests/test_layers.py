"""The import-layer check (nodtamp.bench.layers) on the real tree, on a planted bad arrow, and in a
fresh interpreter."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from nodtamp.bench import layers


def test_the_package_has_no_arrow_against_the_layers():
    bad = layers.check(layers.scan())
    assert not bad, "\n".join(map(str, bad))


def _package(tmp_path, files: dict[str, str]):
    root = tmp_path / "nodtamp"
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(textwrap.dedent(text))
    return root


def test_a_planted_arrow_up_and_into_ground_truth_is_found(tmp_path):
    root = _package(
        tmp_path,
        {
            "__init__.py": "",
            "geometry.py": "from nodtamp.errors import NodTampError\n",
            "errors.py": "",
            "skills/__init__.py": "",
            "skills/adapt.py": """
                import numpy

                def f():
                    from nodtamp.tasks.scene import Scene  # a local import is still an arrow
                    return Scene
            """,
            "tasks/__init__.py": "",
            "tasks/scene.py": "from ..skills import adapt\n",
            "planning/__init__.py": "from nodtamp.sim.kinematics import X\nfrom nodtamp.sim import world\n",
            "sim/__init__.py": "",
            "evaluate.py": "from nodtamp.bench import ndf\n",
            "bench/__init__.py": "",
        },
    )
    arrows = layers.scan(root)
    found = {(a.importer, a.imported) for a in arrows}
    assert ("tasks.scene", "skills") in found  # relative import resolved
    assert ("skills.adapt", "tasks.scene") in found
    bad = {(v.arrow.importer, v.arrow.imported): v.reason for v in layers.check(arrows)}
    assert "runs up" in bad[("skills.adapt", "tasks.scene")]
    assert "runs up" in bad[("planning", "sim")]
    assert "bench" in bad[("evaluate", "bench")]
    assert ("planning", "sim.kinematics") not in bad  # the robot's own model is allowed
    assert ("tasks.scene", "skills") not in bad  # downwards
    assert ("geometry", "errors") not in bad


def test_the_command_prints_the_graph_and_passes():
    r = subprocess.run([sys.executable, "-m", "nodtamp.bench.layers"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "planning" in r.stdout and "->" in r.stdout


ROBOT_MODEL = ("nodtamp.sim.kinematics", "nodtamp.sim.dls", "nodtamp.sim.client", "nodtamp.sim.robot")


def test_importing_the_planning_path_loads_no_ground_truth():
    code = (
        "import sys\n"
        "import nodtamp, nodtamp.perception, nodtamp.ndf, nodtamp.skills, nodtamp.planning, nodtamp.planning.motion\n"
        "import nodtamp.planning.refine, nodtamp.methods, nodtamp.plan, nodtamp.solve\n"
        "print('\\n'.join(sorted(m for m in sys.modules if m.startswith('nodtamp'))))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    loaded = r.stdout.split()
    forbidden = [
        m
        for m in loaded
        if m.startswith(("nodtamp.tasks", "nodtamp.shapes", "nodtamp.bench", "nodtamp.evaluate", "nodtamp.report"))
        or (m.startswith("nodtamp.sim.") and m not in ROBOT_MODEL)
    ]
    assert not forbidden, forbidden
    assert "nodtamp.planning.skeleton" in loaded and "nodtamp.skills.adaptation" in loaded
