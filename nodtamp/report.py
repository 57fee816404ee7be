"""``nodtamp report``: the paper's tables from trial JSONL files (``nodtamp eval``), with plots.

Reads every ``*.jsonl`` under a results folder and writes a Markdown page with:

* the success-rate table in the paper's layout (Table 2: tasks x methods): per cell our rate, its
  successes / trials and the seed split they come from (``report`` or ``dev``; a cell whose folder holds
  both counts the report trials and says how many others it left out), the 95 % Wilson score interval,
  and the paper's number;
* the variants of ``ours`` (:mod:`nodtamp.report_variants`): closed loop (``--replan N``), friction
  grasps, reach-only layouts beside the plain cell of each task, and the depth-noise sweep of every task
  with ``ours`` trials at two or more noise levels, as a table and ``success_vs_noise.png``;
* the runtime breakdown by planning stage (median seconds) and ``time_vs_length.png`` (planning time
  against the number of adapted trajectory poses);
* layout rejections: per task, the fraction of the drawn layouts each layout check rejected;
* ``compatibility_heatmap.png``: the reasoner's cost table of a TableClearHard trial (pick demos x
  place/insert demos), like the paper's feature-matching figure;
* where trial lines carry ``corrections_used``: per task and method, the fraction of planned skills on
  which each correction outside the paper fired and was taken.

``--json`` writes ``success.<task>.<method>`` (rate), ``trials.<task>.<method>``, ``ci95.<task>.<method>``
(``[lo, hi]``), ``split.<task>.<method>`` (``report`` / ``dev``), ``not_pooled.<task>.<method>`` (split ->
trials left out, only for cells whose folder mixes splits), ``replan.<task>``, ``friction.<task>``,
``layouts.<task>``, ``noise.<task>.<sigma_cm>`` (rate) and ``noise_ci95.<task>.<sigma_cm>`` (see
:mod:`nodtamp.report_variants`), ``runtime.<stage>`` (median seconds), ``layout_rejection.<task>`` (``scenes``,
``layouts`` drawn and per check -- ``footprint``, ``reach``, ``approach``, ``other`` -- the fraction of the
drawn layouts it rejected) and ``corrections.<task>.<method>.<correction>`` (``fired`` / ``taken``
fractions and ``skills``). :func:`update_results_block` writes the success table into a Markdown file (the
README) between ``<!-- results:start -->`` and ``<!-- results:end -->``. The README table lives in
:mod:`nodtamp.report_table`, the statistics in :mod:`nodtamp.report_stats`, the plots in
:mod:`nodtamp.report_plots`.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.report_plots import plot_heatmap, plot_success, plot_time
from nodtamp.report_stats import (
    cell_of,
    corrections_use,
    first_binding,
    heatmap_table,
    layout_rejection,
    pairing,
    row_split,
    seed_ranges,
)
from nodtamp.report_table import (
    METHOD_ORDER,
    PAPER_TABLE,
    TASKS,
    _ordered_methods,
    _ordered_tasks,
    results_table,
    update_results_block,
)
from nodtamp.report_variants import variant_figures, variant_sections

__all__ = ["PAPER_TABLE", "build_report", "first_binding", "results_table", "update_results_block"]

STAGES = ("perception", "skeleton", "reasoning", "adaptation", "motion", "planning_total", "execution")

def _rows(results_dir: Path) -> list[dict[str, Any]]:
    from nodtamp.evaluate import read_results

    files = sorted(results_dir.rglob("*.jsonl"))
    if not files:
        raise InvalidInputError("results folder", str(results_dir), "a folder with nodtamp eval *.jsonl files")
    rows, seen = [], set()
    for f in files:
        for r in read_results(f):
            r = {**r, "method": method_label(r)}
            key = (r["task"], r["method"], r["seed"], r.get("noise_cm", 0.0))
            if key not in seen:  # the same trial in two files counts once
                seen.add(key)
                rows.append({**r, "_file": str(f.relative_to(results_dir))})
    return rows


def method_label(r: dict[str, Any]) -> str:
    """A trial's column: its method, with the execution variants it ran under (``ours replan3`` for
    ``--replan 3``, ``ours friction`` for ``--grasp friction``), so variants are never pooled."""
    label = str(r["method"])
    if int(r.get("replan", 0) or 0) > 0:
        label += f" replan{int(r['replan'])}"
    if r.get("grasp_mode", "constraint") not in (None, "constraint"):
        label += f" {r['grasp_mode']}"
    if r.get("ndf_weights"):
        label += f" ndf={Path(str(r['ndf_weights'])).name}"
    if r.get("layouts", "all") not in (None, "all"):
        label += f" {r['layouts']}-layouts"
    return label


def eval_command(rows: list[dict[str, Any]], out: str) -> str:
    """The ``nodtamp eval`` command that makes the trials ``rows`` (one cell: one task, method label and
    noise level) in the file ``out``: ``--split report --trials N`` for report seeds, ``--split dev --seed S
    --trials N`` for a run of development seeds (several runs: one command per run, joined by ``;``)."""
    r0 = rows[0]
    base = f"nodtamp eval --task {r0['task']} --method {str(r0['method']).split(' ')[0]}"
    flags = ""
    if int(r0.get("replan", 0) or 0):
        flags += f" --replan {int(r0['replan'])}"
    if r0.get("grasp_mode") not in (None, "constraint"):
        flags += f" --grasp {r0['grasp_mode']}"
    if float(r0.get("noise_cm", 0.0)):
        flags += f" --noise-cm {float(r0['noise_cm']):g}"
    if r0.get("layouts") not in (None, "all"):
        flags += f" --layouts {r0['layouts']}"
    if r0.get("ndf_weights"):
        flags += f" --ndf-weights {r0['ndf_weights']}"
    report = [r for r in rows if row_split(r) == "report"]
    parts = [f"{base} --split report --trials {len(report)}{flags} --out {out}"] if report else []
    for run in seed_ranges(int(r["seed"]) for r in rows if row_split(r) == "dev").split(", "):
        if run:
            a, _, b = run.partition("-")
            n = int(b or a) - int(a) + 1
            parts.append(f"{base} --split dev --seed {a} --trials {n}{flags} --out {out}")
    return "; ".join(parts)


def _provenance(rows: list[dict[str, Any]], folder: str) -> list[str]:
    """Markdown lines: for every results file, the cells its counted trials fill, their seeds, the commits
    that ran them and the exact ``nodtamp eval`` command that makes them (:func:`eval_command`)."""
    cells: dict[str, dict[tuple[str, str, float], list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        cells[r["_file"]][(str(r["task"]), str(r["method"]), float(r.get("noise_cm", 0.0)))].append(r)
    lines = [
        "## Where the trials come from",
        "",
        "Every cell, the file its trials are in, their seeds and the commit that ran them; the commands that "
        "make each file follow the table.",
        "",
        "| file | task | method | noise (cm) | trials | seeds | commit |",
        "|---|---|---|---|---|---|---|",
    ]
    commands = []
    for f in sorted(cells):
        for (task, method, n), rs in sorted(cells[f].items()):
            commits = ", ".join(sorted({str(r.get("commit") or "?") for r in rs}))
            splits = defaultdict(list)
            for r in rs:
                splits[row_split(r)].append(int(r["seed"]))
            seeds = "; ".join(
                f"report ({len(v)})" if s == "report" else f"dev {seed_ranges(v)}" for s, v in sorted(splits.items())
            )
            lines.append(f"| {f} | {task} | {method} | {n:g} | {len(rs)} | {seeds} | {commits} |")
            commands.append(eval_command(rs, f"{folder}/{f}"))
    return lines + ["", "```bash", *commands, "```", ""]


def _success_section(rows: list[dict[str, Any]], figures: dict[str, Any], folder: Path) -> list[str]:
    """The tasks x methods table (trials without noise) and the problem-suite table, filling ``success`` /
    ``trials`` / ``ci95`` / ``split`` / ``not_pooled`` of ``figures`` for every cell. The tasks table has
    the methods' plain cells; a task's variants of ``ours`` (``ours replan3``, ...) are in the variants
    section (:mod:`nodtamp.report_variants`), unless the folder has only variants of it. Draws
    ``folder/success_by_method.png``."""
    by_cell: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if float(r.get("noise_cm", 0.0)) == 0.0:
            by_cell[(str(r["task"]), str(r["method"]))].append(r)
    cells = {}
    mixed = []
    for (t, m), rs in by_cell.items():
        cell = cells[(t, m)] = cell_of(rs)
        assert cell is not None
        figures["success"].setdefault(t, {})[m] = cell.rate
        figures["trials"].setdefault(t, {})[m] = cell.trials
        figures["ci95"].setdefault(t, {})[m] = list(cell.ci95)
        figures["split"].setdefault(t, {})[m] = cell.split
        if cell.left_out:
            figures.setdefault("not_pooled", {}).setdefault(t, {})[m] = dict(cell.left_out)
            mixed.append(f"{t} / {m}")
    all_tasks = {t for t, _ in by_cell}
    tasks = [t for t in _ordered_tasks(all_tasks) if t in TASKS]
    plain = {m for t, m in by_cell if t in TASKS and " " not in m}
    methods = _ordered_methods(plain or {m for t, m in by_cell if t in TASKS})
    lines = []
    if tasks:
        lines += ["| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
        for t in tasks:
            cols = []
            for m in methods:
                # ours-paper is the paper's method: its figure is the paper's NOD-TAMP one.
                paper = PAPER_TABLE.get(t, {}).get("ours" if m == "ours-paper" else m)
                ps = f" ({paper:.2f})" if paper is not None else ""
                cols.append((cells[(t, m)].text() if (t, m) in cells else "-") + ps)
            lines.append(f"| {t} | " + " | ".join(cols) + " |")
        lines += ["", "![success per task and method](success_by_method.png)", ""]
        plot_success({t: {m: (cells[(t, m)].rate, *cells[(t, m)].ci95) for m in methods if (t, m) in cells}
                      for t in tasks}, {t: PAPER_TABLE.get(t, {}).get("ours") for t in tasks},
                     folder / "success_by_method.png")
    problems = [t for t in _ordered_tasks(all_tasks) if t not in TASKS]
    if problems:
        labels = _ordered_methods({m for t, m in by_cell if t not in TASKS})
        lines += [
            "## Problems no demo shows",
            "",
            "Each problem with the statuses its trials ended in (`SOLVED` plans whose execution missed the goal "
            "count as failures in the rate).",
            "",
            "| problem | " + " | ".join(labels) + " | statuses |",
            "|---|" + "---|" * (len(labels) + 1),
        ]
        for t in problems:
            cols = [cells[(t, m)].text() if (t, m) in cells else "-" for m in labels]
            statuses: dict[str, int] = defaultdict(int)
            for m in labels:
                for r in by_cell.get((t, m), []):
                    statuses[f"{m}: {r.get('status')}"] += 1
            st = ", ".join(f"{k} {v}" for k, v in sorted(statuses.items()))
            lines.append(f"| {Path(t).stem if t.endswith('.pddl') else t} | " + " | ".join(cols) + f" | {st} |")
        lines.append("")
    if mixed:
        lines += [
            "Cells whose folder holds trials of both seed splits count only the report seeds; the trials left "
            "out are named in the cell (\"not pooled\"): " + ", ".join(mixed) + ".",
            "",
        ]
    return lines


def _runtime_section(ours: list[dict[str, Any]], figures: dict[str, Any], folder: Path) -> list[str]:
    lines = ["## Runtime by stage (median seconds, method `ours`)", ""]
    lines += ["| stage | median s | max s |", "|---|---|---|"]
    for st in STAGES:
        vals = [r["timings"][st] for r in ours if st in r.get("timings", {})]
        if vals:
            figures["runtime"][st] = float(np.median(vals))
            lines.append(f"| {st} | {np.median(vals):.2f} | {np.max(vals):.2f} |")
    plot_time(ours, folder / "time_vs_length.png")
    lines += ["", "![planning time vs trajectory length](time_vs_length.png)", ""]
    stages: dict[str, int] = defaultdict(int)
    for r in ours:
        if not r["success"]:
            stages[r.get("failure_stage") or "execution"] += 1
    if stages:
        lines += ["## Where `ours` failed", "", "| stage | trials |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(stages.items())] + [""]
    return lines


def _layout_section(rows: list[dict[str, Any]], figures: dict[str, Any]) -> list[str]:
    rejection = layout_rejection(rows)
    if not rejection:
        return []
    figures["layout_rejection"] = rejection
    lines = [
        "## Layout rejections",
        "",
        "Layouts are drawn by rejection (`nodtamp.tasks.layout`). Per task, over one scene per seed of its "
        "trials: the layouts drawn and the fraction of them each check rejected -- footprints closer than "
        "3 cm (`footprint`), a needed grasp or placement out of the Panda's reach (`reach`, IK), the "
        "demonstrated approach running into a fixture (`approach`), any other task check (`other`).",
        "",
        "| task | scenes | layouts drawn | footprint | reach | approach | other |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in _ordered_tasks(set(rejection)):
        f = rejection[t]
        lines.append(
            f"| {t} | {f['scenes']} | {f['layouts']} | {f['footprint']:.2f} | {f['reach']:.2f} | "
            f"{f['approach']:.2f} | {f['other']:.2f} |"
        )
    return lines + [""]


def _pairing_section(rows: list[dict[str, Any]], figures: dict[str, Any]) -> list[str]:
    paired = pairing(rows)
    if not paired:
        return []
    lines = [
        "## TableClearHard pairing",
        "",
        "The first binding of each trial: does the mug inserted into the cabinet get the handle grasp and the "
        "mug placed in the bin the rim grasp (the only pairing whose demos fit together)?",
        "",
        "| method | paired as demonstrated | trials |",
        "|---|---|---|",
    ]
    for m in [m for m in METHOD_ORDER if m in paired]:
        ok, n = paired[m]
        figures.setdefault("pairing", {})[m] = {"paired": ok, "trials": n}
        lines.append(f"| {m} | {ok} | {n} |")
    return lines + [""]


def _corrections_section(rows: list[dict[str, Any]], figures: dict[str, Any]) -> list[str]:
    corrections = corrections_use(rows)
    if not corrections:
        return []
    figures["corrections"] = corrections
    names = sorted({n for per in corrections.values() for uses in per.values() for n, c in uses.items() if c["fired"]})
    lines = [
        "## Corrections outside the paper",
        "",
        "Per task and method, for each correction that fired anywhere: the fraction of planned skills on which "
        "its result was taken (it replaced the paper's) / on which it fired (its condition held), from the "
        "trials' `corrections_used`; `grasp check on picks`: the fraction of picks whose grasp is the grasp "
        "check's.",
        "",
        "| task | method | skills | grasp check on picks | " + " | ".join(names) + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    for t in _ordered_tasks(set(corrections)):
        for m in _ordered_methods(set(corrections[t])):
            uses = corrections[t][m]
            if not uses:  # a method without corrections (ours-paper, ndf+)
                continue
            n = max((c["skills"] for c in uses.values()), default=0)
            gc = uses.get("grasp_check", {})
            on_picks = f"{gc['taken_on_picks']:.2f} of {gc['picks']}" if "picks" in gc else "-"
            cols = [f"{uses[k]['taken']:.2f} / {uses[k]['fired']:.2f}" if k in uses else "-" for k in names]
            lines.append(f"| {t} | {m} | {n} | {on_picks} | " + " | ".join(cols) + " |")
    return lines + [""]


def build_report(
    results_dir: str | os.PathLike[str],
    out: str | os.PathLike[str] = "docs/RESULTS.md",
    json_path: str | os.PathLike[str] | None = None,
    command: str = "",
    readme: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Write the report (Markdown + PNGs beside it); returns the JSON figures. ``readme``: also rewrite
    the results block of that Markdown file (:func:`update_results_block`)."""
    rows = _rows(Path(results_dir))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {"success": {}, "trials": {}, "ci95": {}, "split": {}, "noise": {}, "runtime": {}}
    lines = ["# Results", ""]
    if command:
        lines += ["Made by:", "", "```bash", command, "```", ""]
    lines += [
        f"{len(rows)} trials from `{results_dir}`. Each cell: our success rate, successes/trials and the seeds "
        "they ran on (`report`: the report seeds; `dev`: development seeds), the 95 % Wilson score interval "
        "in square brackets and, in brackets, the paper's Table 2 figure. Trials run on the 9 held-out "
        "instances.",
        "",
    ]
    lines += _success_section(rows, figures, out.parent)
    ours = [r for r in rows if r["method"] == "ours" and float(r.get("noise_cm", 0.0)) == 0.0] or rows
    lines += _runtime_section(ours, figures, out.parent)
    figures.update(variant_figures(rows))
    lines += variant_sections(rows, out.parent)
    lines += _layout_section(rows, figures)
    lines += _provenance(rows, Path(results_dir).as_posix())
    lines += _pairing_section(rows, figures)
    table = heatmap_table(rows)
    if table is not None:
        plot_heatmap(table, out.parent / "compatibility_heatmap.png")
        lines += ["## TableClearHard compatibility", "", "![compatibility heatmap](compatibility_heatmap.png)", ""]
    lines += _corrections_section(rows, figures)
    out.write_text("\n".join(lines) + "\n")
    if json_path is not None:
        Path(json_path).write_text(json.dumps(figures, indent=1) + "\n")
    if readme is not None:
        update_results_block(readme, figures)
    return figures
