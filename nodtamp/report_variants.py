"""The variants of ``ours`` in a report: closed loop, grasp physics, layout filter and depth noise.

Every variant is ``ours`` run again with one setting changed (``nodtamp eval --replan N``, ``--grasp
friction``, ``--layouts reach``, ``--noise-cm SIGMA``), on the same seeds; a report shows each beside the
plain ``ours`` cell of its task (the trial lines' method labels, ``nodtamp.report.method_label``, keep
the variants apart). :func:`variant_figures` gives the report JSON's

* ``replan.<task>``: ``{"0": rate, "<N>": rate}`` (open loop and ``--replan N``);
* ``friction.<task>``: ``{"constraint": rate, "friction": rate}`` (how the simulator holds a grasp);
* ``layouts.<task>``: ``{"all": rate, "reach": rate}`` (layouts every check passed, or reach alone);
* ``noise.<task>.<sigma_cm>``: rate, and ``noise_ci95.<task>.<sigma_cm>``: ``[lo, hi]``, for every task
  with ``ours`` trials at two or more depth-noise levels.

:func:`variant_sections` gives the Markdown and draws ``success_vs_noise.png``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nodtamp.report_stats import Cell, cell_of
from nodtamp.report_table import _ordered_tasks

__all__ = ["FRICTION_TOLERANCE", "variant_figures", "variant_sections"]

#: The issue's rule for the default grasp physics: friction alone replaces the constraint where it keeps
#: ``ours`` within this much of it on every task.
FRICTION_TOLERANCE = 0.05

_VARIANTS = (
    # (figure key, column of the plain cell, the variant's label suffix -> its column)
    ("replan", "0", " replan"),
    ("friction", "constraint", " friction"),
    ("layouts", "all", " reach-layouts"),
)


def _cells(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, float], Cell]:
    by: dict[tuple[str, str, float], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        label = str(r["method"])
        if label == "ours" or label.startswith("ours "):
            by[(str(r["task"]), label, float(r.get("noise_cm", 0.0)))].append(r)
    return {k: c for k, v in by.items() if (c := cell_of(v)) is not None}


def _variant_cells(cells: Mapping[tuple[str, str, float], Cell]) -> dict[str, dict[str, dict[str, Cell]]]:
    """key -> task -> column -> cell, for the tasks that have both the variant and the plain ``ours`` cell
    (a problem run only with a variant is in the problems' table, ``nodtamp.report``)."""
    out: dict[str, dict[str, dict[str, Cell]]] = {}
    for key, plain, suffix in _VARIANTS:
        for (task, label, noise), cell in cells.items():
            if noise or not label.startswith("ours" + suffix):
                continue
            column = label[len("ours" + suffix):] if key == "replan" else label[len("ours "):].removesuffix("-layouts")
            if " " in column.strip():  # a label with two variants (replan and friction): not a one-setting row
                continue
            if (task, "ours", 0.0) not in cells:  # a variant without its plain cell (the problem suite's)
                continue
            per_task = out.setdefault(key, {}).setdefault(task, {})
            per_task[plain] = cells[(task, "ours", 0.0)]
            per_task[column] = cell
    plains = {p for _, p, _ in _VARIANTS}
    for per_key in out.values():  # the plain cell first, then the variants in order
        for task, cols in per_key.items():
            per_key[task] = dict(sorted(cols.items(), key=lambda kv: (kv[0] not in plains, kv[0])))
    return out


def _noise_cells(cells: Mapping[tuple[str, str, float], Cell]) -> dict[str, dict[float, Cell]]:
    by: dict[str, dict[float, Cell]] = defaultdict(dict)
    for (task, label, noise), cell in cells.items():
        if label == "ours":
            by[task][noise] = cell
    return {t: v for t, v in by.items() if len(v) >= 2}


def variant_figures(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The report JSON's ``replan``, ``friction``, ``layouts``, ``noise`` and ``noise_ci95`` (module
    docstring) from report rows (method labels applied); keys without any trial are left out, ``noise``
    is always there."""
    cells = _cells(rows)
    figures: dict[str, Any] = {}
    for key, per_task in _variant_cells(cells).items():
        figures[key] = {t: {c: cell.rate for c, cell in cols.items()} for t, cols in per_task.items()}
    noise = _noise_cells(cells)
    figures["noise"] = {t: {f"{n:g}": c.rate for n, c in sorted(v.items())} for t, v in noise.items()}
    if noise:
        figures["noise_ci95"] = {t: {f"{n:g}": list(c.ci95) for n, c in sorted(v.items())} for t, v in noise.items()}
    return figures


def variant_sections(rows: Sequence[Mapping[str, Any]], folder: Path) -> list[str]:
    """Markdown: the table of ``ours``'s one-setting variants per task, the friction rule's verdict and
    the noise sweep (with ``folder/success_vs_noise.png``)."""
    from nodtamp.report_plots import plot_noise

    cells = _cells(rows)
    variants = _variant_cells(cells)
    lines: list[str] = []
    if variants:
        columns = [(key, col) for key, plain, _ in _VARIANTS if key in variants
                   for col in [plain] + sorted({c for cols in variants[key].values() for c in cols} - {plain})]
        head = {"replan": "replan {}", "friction": "{} grasps", "layouts": "{} layouts"}
        tasks = _ordered_tasks({t for per in variants.values() for t in per})
        lines += [
            "## Variants of `ours`",
            "",
            "`ours` with one setting changed, on the same seeds: replans allowed in closed loop (`--replan N`; "
            "0 is open loop), how the simulator holds a grasp (`--grasp`: the bounded fixed constraint, or "
            "finger friction alone) and which checks may reject a drawn layout (`--layouts`: all, or reach "
            "alone).",
            "",
            "| task | " + " | ".join(head[k].format(c) for k, c in columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for t in tasks:
            row = [variants.get(k, {}).get(t, {}).get(c) for k, c in columns]
            lines.append(f"| {t} | " + " | ".join("-" if c is None else c.text() for c in row) + " |")
        lines.append("")
        friction = variants.get("friction", {})
        paired = {t: v for t, v in friction.items() if "constraint" in v and "friction" in v}
        if paired:
            within = [t for t, v in paired.items() if v["constraint"].rate - v["friction"].rate <= FRICTION_TOLERANCE]
            lines += [
                f"Friction alone keeps `ours` within {FRICTION_TOLERANCE:.2f} of the constraint on {len(within)} of "
                f"{len(paired)} tasks" + (f" (not on {', '.join(sorted(set(paired) - set(within)))})."
                                          if len(within) < len(paired) else "."),
                "",
            ]
    noise = _noise_cells(cells)
    if noise:
        sigmas = sorted({n for v in noise.values() for n in v})
        tasks = _ordered_tasks(set(noise))
        lines += [
            "## Noise sweep (`ours`)",
            "",
            "Gaussian depth noise of sigma (cm) on every camera pixel; `tool_hang_stage1` is ToolHang's first "
            "stage (the frame into the stand).",
            "",
            "| sigma (cm) | " + " | ".join(Path(t).stem if t.endswith(".pddl") else t for t in tasks) + " |",
            "|---|" + "---|" * len(tasks),
        ]
        for n in sigmas:
            row = [noise[t].get(n) for t in tasks]
            lines.append(f"| {n:g} | " + " | ".join("-" if c is None else c.text() for c in row) + " |")
        plot_noise({t: {n: (c.successes, c.trials) for n, c in noise[t].items()} for t in tasks},
                   folder / "success_vs_noise.png")
        lines += ["", "![success vs noise](success_vs_noise.png)", ""]
    return lines
