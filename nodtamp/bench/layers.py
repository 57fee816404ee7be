"""The import-layer check: ``python -m nodtamp.bench.layers`` prints the import graph between the
package's units and exits 1 on an arrow against the layers.

Every ``import`` / ``from ... import`` in every module is read from the source (function-local ones
included: a lazy import is still an arrow), so the check sees the real graph, not only what loading a
module happens to execute.

Two rules:

* **Layers.** Each unit (a package, a module, or a named sub-module such as ``sim.kinematics``) sits on
  one layer of :data:`LAYERS`; a unit imports only units on its own layer or below.
* **Benches are leaves.** Only the command line imports ``nodtamp.bench``.
* **The planning path knows no ground truth.** The units of :data:`PLANNING_PATH` (perception, the
  descriptor field, skills, planning, methods, plan, solve) never import the ones of
  :data:`GROUND_TRUTH` (benchmark tasks, procedural shapes, the simulated world, the benches, the
  harness), with the exceptions in :data:`ALLOWED` (the descriptor field's training and model inspection
  sample procedural shapes; nothing the planner calls loads them).
"""

from __future__ import annotations

import ast
import sys
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]

#: Layers, bottom first. A unit name is matched against a module's dotted name (without ``nodtamp.``)
#: by longest prefix: ``sim.kinematics`` before ``sim``.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "digest"),
    ("geometry", "geometry_torch", "backend", "plan"),
    ("shapes",),
    ("ndf", "perception", "sim.kinematics", "sim.dls", "sim.client", "sim.robot"),
    ("skills",),
    ("planning",),
    ("methods",),
    ("solve",),
    ("sim",),
    ("tasks",),
    ("ray_trials",),
    ("evaluate", "bench"),
    ("report", "report_stats", "report_plots", "report_table", "report_variants", "cli_demos"),
    ("campaign",),
    ("cli", "__init__", "__main__"),
)

PLANNING_PATH: tuple[str, ...] = ("perception", "ndf", "skills", "planning", "methods", "plan", "solve")
GROUND_TRUTH: tuple[str, ...] = (
    "tasks", "shapes", "sim", "bench", "evaluate", "report", "report_stats", "report_plots", "report_table", "cli",
    "cli_demos", "campaign", "ray_trials", "report_variants",
)
#: The only units that may import ``bench``: nothing the library runs depends on a benchmark.
BENCH_USERS: tuple[str, ...] = ("cli", "__main__")
#: Units on the planning path that may import a ground-truth unit: (importer prefix, imported prefix).
#: The robot's own model (kinematics, the PyBullet body for collision checks) is not ground truth.
ALLOWED: tuple[tuple[str, str], ...] = (
    ("ndf.training", "shapes"),
    ("ndf.training_run", "shapes"),
    ("ndf.inspect", "shapes"),
    ("", "sim.kinematics"),
    ("", "sim.dls"),
    ("", "sim.client"),
    ("", "sim.robot"),
)


@dataclass(frozen=True)
class Arrow:
    """One import: ``importer`` (dotted module name without ``nodtamp.``) imports ``imported`` at
    ``line`` of ``path``."""

    importer: str
    imported: str
    path: str
    line: int


@dataclass(frozen=True)
class Violation:
    arrow: Arrow
    reason: str

    def __str__(self) -> str:
        a = self.arrow
        return f"{a.path}:{a.line}: nodtamp.{a.importer} -> nodtamp.{a.imported}: {self.reason}"


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str:
    base = module.split(".") if module != "__init__" else []
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join([*base, name] if name else base)


def scan(root: Path = PACKAGE_DIR) -> list[Arrow]:
    """Every import between modules of the package rooted at ``root`` (a ``nodtamp`` folder)."""
    arrows: list[Arrow] = []
    pkg = root.name
    for path in sorted(root.rglob("*.py")):
        module = _module_name(path, root)
        is_package = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    mod = _resolve_relative(module, is_package, node.level, node.module)
                    targets = [f"{pkg}.{mod}" if mod else pkg]
                else:
                    targets = [node.module or ""]
                # ``from nodtamp import sim`` imports the sub-package ``sim``.
                if targets[0] == pkg:
                    targets = [f"{pkg}.{a.name}" for a in node.names]
            for t in targets:
                if t == pkg or t.startswith(pkg + "."):
                    imported = t[len(pkg) + 1 :] or "__init__"
                    arrows.append(Arrow(module, imported, str(path.relative_to(root.parent)), node.lineno))
    return arrows


def unit_of(module: str) -> str:
    """The unit of :data:`LAYERS` a module belongs to (longest matching prefix)."""
    best = ""
    for layer in LAYERS:
        for unit in layer:
            if (module == unit or module.startswith(unit + ".")) and len(unit) > len(best):
                best = unit
    return best or module.split(".")[0]


def layer_of(unit: str) -> int:
    for i, layer in enumerate(LAYERS):
        if unit in layer:
            return i
    return len(LAYERS)  # an unknown unit: reported by ``check``


def _under(module: str, prefixes: Iterable[str]) -> bool:
    return any(p == "" or module == p or module.startswith(p + ".") for p in prefixes)


def check(arrows: Iterable[Arrow]) -> list[Violation]:
    """The arrows against the two rules of the module docstring."""
    out: list[Violation] = []
    for a in arrows:
        u, v = unit_of(a.importer), unit_of(a.imported)
        if u == v:
            continue
        lu, lv = layer_of(u), layer_of(v)
        if lu == len(LAYERS) or lv == len(LAYERS):
            out.append(Violation(a, f"unit {u if lu == len(LAYERS) else v!r} is on no layer (add it to LAYERS)"))
            continue
        if lv > lu:
            out.append(Violation(a, f"runs up: {u} (layer {lu}) imports {v} (layer {lv})"))
            continue
        if v == "bench" and u not in BENCH_USERS:
            out.append(Violation(a, "library code imports a bench"))
            continue
        if _under(a.importer, PLANNING_PATH) and _under(a.imported, GROUND_TRUTH):
            if not any(_under(a.importer, [i]) and _under(a.imported, [j]) for i, j in ALLOWED):
                out.append(Violation(a, "the planning path imports ground truth"))
    return out


def graph(arrows: Iterable[Arrow]) -> Counter[tuple[str, str]]:
    """Import counts between units (arrows inside a unit left out)."""
    pairs = ((unit_of(a.importer), unit_of(a.imported)) for a in arrows)
    return Counter((u, v) for u, v in pairs if u != v)


def format_graph(edges: Counter[tuple[str, str]]) -> str:
    lines = []
    def order(kv: tuple[tuple[str, str], int]) -> tuple:
        (u, v), _ = kv
        return (-layer_of(u), u, layer_of(v), v)

    for (u, v), n in sorted(edges.items(), key=order):
        lines.append(f"  {u:<16} (layer {layer_of(u):>2}) -> {v:<16} (layer {layer_of(v):>2})  {n}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    arrows = scan()
    print(f"import graph between units of nodtamp ({len(arrows)} imports):")
    print(format_graph(graph(arrows)))
    bad = check(arrows)
    if bad:
        print(f"\n{len(bad)} arrow(s) against the layers:")
        for v in bad:
            print("  " + str(v))
        return 1
    print("\nno arrow against the layers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
