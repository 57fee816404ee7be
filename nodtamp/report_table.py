"""The README's success table: tasks x methods from ``nodtamp report``'s figures, in the paper's order and
beside the paper's Table 2 row, and the block of a Markdown file it is written into."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError
from nodtamp.report_stats import wilson_interval

__all__ = ["METHOD_ORDER", "PAPER_TABLE", "RESULTS_END", "RESULTS_START", "TASKS", "results_table",
           "update_results_block"]

TASKS = ("MugPicking", "MugInsertion", "TableClear", "TableClearHard", "ToolHang")
METHOD_ORDER = ("ndf+", "mimicgen+", "nsc", "o-mp", "o-sr", "ours-paper", "ours")
RESULTS_START = "<!-- results:start -->"
RESULTS_END = "<!-- results:end -->"

# NOD-TAMP (CoRL 2024), Table 2 (customised tabletop tasks): success rates.
PAPER_TABLE = {
    "MugPicking": {"ndf+": 0.80, "mimicgen+": 0.70, "nsc": 0.85, "o-mp": 0.80, "o-sr": 0.85, "ours": 0.85},
    "MugInsertion": {"ndf+": 0.75, "mimicgen+": 0.55, "nsc": 0.80, "o-mp": 0.85, "o-sr": 0.80, "ours": 0.90},
    "TableClear": {"ndf+": 0.60, "mimicgen+": 0.75, "nsc": 0.80, "o-mp": 0.75, "o-sr": 0.85, "ours": 0.85},
    "TableClearHard": {"ndf+": 0.40, "mimicgen+": 0.55, "nsc": 0.15, "o-mp": 0.50, "o-sr": 0.10, "ours": 0.80},
    "ToolHang": {"ndf+": 0.00, "mimicgen+": 0.35, "nsc": 0.75, "o-mp": 0.70, "o-sr": 0.75, "ours": 0.75},
}



def _ordered_methods(methods: set[str]) -> list[str]:
    """The methods of the tables, in the paper's order, each followed by its execution variants
    (:func:`method_label`) and its variants with corrections added (``ours-paper+next_minimum``); other
    names are left out."""
    return [v for m in METHOD_ORDER for v in sorted(methods) if v == m or v.startswith((m + " ", m + "+"))]


def _ordered_tasks(tasks: set[str]) -> list[str]:
    return [t for t in TASKS if t in tasks] + sorted(tasks - set(TASKS))


def results_table(figures: Mapping[str, Any]) -> list[str]:
    """The README's success table (Markdown lines) from report figures (``build_report``'s, or
    ``docs/results.json``): a row per method, a column per benchmark task, ``successes/trials`` and the
    95 % Wilson interval per cell (a cell of development seeds marked ``dev``), the paper's Table 2 row for
    ``ours`` below it, then one line per problem outside the five tasks."""
    success, trials = figures.get("success", {}), figures.get("trials", {})
    splits = figures.get("split", {})
    tasks = [t for t in TASKS if t in success]
    methods = _ordered_methods({m for t in tasks for m in success[t]})

    def cell(t: str, m: str) -> str:
        rate, n = success.get(t, {}).get(m), trials.get(t, {}).get(m)
        if rate is None:
            return "-"
        if not n:
            return f"{rate:.2f}"
        k = round(rate * n)
        lo, hi = wilson_interval(k, n)
        dev = " dev" if splits.get(t, {}).get(m) == "dev" else ""
        return f"{k}/{n}{dev} [{lo:.2f}, {hi:.2f}]"

    trial_counts = sorted({n for t in tasks for n in trials.get(t, {}).values()})
    lines = [
        f"`nodtamp eval`, {'/'.join(map(str, trial_counts)) or 'N'} trials a cell; successes / trials and the "
        "95 % Wilson interval, on the report seeds unless marked `dev` (`nodtamp report` writes this block "
        "from `docs/results.json`).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    # ours, the paper's row, ours' variants, then the ablations and baselines as the paper lists them.
    variants = [m for m in methods if m.startswith("ours ")]
    order = [m for m in ("ours",) if m in methods] + variants
    order += [m for m in reversed(methods) if m not in order]
    for m in order:
        lines.append(f"| {m} | " + " | ".join(cell(t, m) for t in tasks) + " |")
        if m == "ours":
            paper = [PAPER_TABLE.get(t, {}).get("ours") for t in tasks]
            paper_cells = ("-" if v is None else f"{v:.2f}" for v in paper)
            lines.append("| *paper: NOD-TAMP, Table 2* | " + " | ".join(paper_cells) + " |")
    others = sorted(set(success) - set(TASKS))
    if others:
        lines.append("")
        for t in others:
            name = Path(t).stem
            ms = reversed(_ordered_methods(set(success[t])))
            lines.append(f"- `{name}`: " + ", ".join(f"{m} {cell(t, m)}" for m in ms))
    return lines


def update_results_block(
    markdown: str | os.PathLike[str], figures: Mapping[str, Any] | str | os.PathLike[str] = "docs/results.json"
) -> Path:
    """Rewrite the lines between ``<!-- results:start -->`` and ``<!-- results:end -->`` in the Markdown file
    ``markdown`` with :func:`results_table` of ``figures`` (a dict, or the path of a ``--json`` file such as
    ``docs/results.json``); the rest of the file is kept. Returns the path."""
    if not isinstance(figures, Mapping):
        p = Path(figures)
        if not p.exists():
            raise InvalidInputError("results figures", str(p), "a JSON file written by nodtamp report --json")
        figures = json.loads(p.read_text())
    path = Path(markdown)
    text = path.read_text() if path.exists() else ""
    start, end = text.find(RESULTS_START), text.find(RESULTS_END)
    if start < 0 or end < start:
        raise InvalidInputError(
            "markdown file", str(path), f"a file with a {RESULTS_START} line and, after it, a {RESULTS_END} line"
        )
    body = "\n".join(["", *results_table(figures), ""])
    path.write_text(text[: start + len(RESULTS_START)] + body + "\n" + text[end:])
    return path
