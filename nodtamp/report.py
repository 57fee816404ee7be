"""``nodtamp report``: the paper's tables from trial JSONL files (``nodtamp eval``), with plots.

Reads every ``*.jsonl`` under a results folder and writes a Markdown page with:

* the success-rate table in the paper's layout (Table 2: tasks x methods), our rate with its trial
  count beside the paper's number;
* the noise sweep: trials of ``problems/tool_hang_stage1.pddl`` (the first ToolHang stage) by depth
  noise sigma, as a table and ``success_vs_noise.png``;
* the runtime breakdown by planning stage (median seconds) and ``time_vs_length.png`` (planning time
  against the number of adapted trajectory poses);
* ``compatibility_heatmap.png``: the reasoner's cost table of a TableClearHard trial (pick demos x
  place/insert demos), like the paper's feature-matching figure;
* where trial lines carry ``corrections_used``: per task and method, the fraction of planned skills on
  which each correction outside the paper fired and was taken.

``--json`` writes ``success.<task>.<method>`` (rate), ``trials.<task>.<method>``, ``noise.<sigma_cm>``
(rate), ``runtime.<stage>`` (median seconds) and ``corrections.<task>.<method>.<correction>``
(``fired`` / ``taken`` fractions and ``skills``). :func:`update_results_block` writes the success table
into a Markdown file (the README) between ``<!-- results:start -->`` and ``<!-- results:end -->``.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError

__all__ = ["PAPER_TABLE", "build_report", "results_table", "update_results_block"]

TASKS = ("MugPicking", "MugInsertion", "TableClear", "TableClearHard", "ToolHang")
METHOD_ORDER = ("ndf+", "mimicgen+", "nsc", "o-mp", "o-sr", "ours-paper", "ours")
NOISE_PROBLEM = "tool_hang_stage1.pddl"  # the first ToolHang stage: the frame into the stand
STAGES = ("perception", "skeleton", "reasoning", "adaptation", "motion", "planning_total", "execution")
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


def _rows(results_dir: Path) -> list[dict[str, Any]]:
    from nodtamp.evaluate import read_results

    files = sorted(results_dir.rglob("*.jsonl"))
    if not files:
        raise InvalidInputError("results folder", str(results_dir), "a folder with nodtamp eval *.jsonl files")
    rows, seen = [], set()
    for f in files:
        for r in read_results(f):
            key = (r["task"], r["method"], r["seed"], r.get("noise_cm", 0.0))
            if key not in seen:  # the same trial in two files counts once
                seen.add(key)
                rows.append({**r, "_file": str(f.relative_to(results_dir))})
    return rows


def _provenance(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown lines: for every results file, the cells its counted trials fill, the commits that ran
    them and the ``nodtamp eval`` command that makes such a cell."""
    cells: dict[str, dict[tuple[str, str, float], list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        cells[r["_file"]][(str(r["task"]), str(r["method"]), float(r.get("noise_cm", 0.0)))].append(r)
    lines = [
        "## Where the trials come from",
        "",
        "Each cell was made by `nodtamp eval --task TASK --method METHOD --trials N --seed 0 --workers 2 "
        "[--noise-cm SIGMA] --out results/FILE` (TASK a task name or a problem file; the seeds are 0..N-1).",
        "",
        "| file | task | method | noise (cm) | trials | commit |",
        "|---|---|---|---|---|---|",
    ]
    for f in sorted(cells):
        for (task, method, n), rs in sorted(cells[f].items()):
            commits = ", ".join(sorted({str(r.get("commit") or "?") for r in rs}))
            lines.append(f"| {f} | {task} | {method} | {n:g} | {len(rs)} | {commits} |")
    return lines + [""]


def _plot_noise(noise: dict[float, tuple[int, int]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = sorted(noise)
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    ax.plot(xs, [noise[x][0] / noise[x][1] for x in xs], "o-")
    ax.set_xlabel("depth noise sigma (cm)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("ToolHang first stage vs noise")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_time(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for task in sorted({r["task"] for r in rows}):
        pts = [(r["trajectory_poses"], r["timings"].get("planning_total")) for r in rows if r["task"] == task]
        pts = [p for p in pts if p[0] > 0 and p[1] is not None]  # a trial that raised has no plan
        if pts:
            x, y = zip(*pts, strict=True)
            ax.scatter(x, y, s=12, label=task)
    ax.set_xlabel("adapted trajectory poses (all skills)")
    ax.set_ylabel("planning time (s)")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_heatmap(table: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    C = np.asarray(table["costs"], dtype=float)
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    im = ax.imshow(C, cmap="viridis_r")
    ax.set_xticks(range(len(table["cols"])), table["cols"], rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(table["rows"])), table["rows"], fontsize=7)
    for i in range(C.shape[0]):
        for j in range(C.shape[1]):
            ax.text(j, i, f"{C[i, j]:.2f}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(im, ax=ax, label="||z_eff - z_pre||")
    ax.set_title("grasp compatibility (feature distance)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _heatmap_table(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The TableClearHard trials' cost tables merged into one matrix: every pick demo seen (rows) x every
    place/insert demo seen (columns), each cell the feature distance of the column's grasp to the row's
    (NaN where no trial compared them). o-sr / nsc trials list every demo of a step, so they fill it."""
    cells: dict[tuple[str, str], float] = {}
    for r in rows:
        if r["task"] != "TableClearHard":
            continue
        for t in r.get("cost_tables", []):
            for i, a in enumerate(t["rows"]):
                for j, b in enumerate(t["cols"]):
                    cells[(a, b)] = float(t["costs"][i][j])
    if not cells:
        return None
    rows_l = sorted({a for a, _ in cells})
    cols_l = sorted({b for _, b in cells})
    costs = [[cells.get((a, b), float("nan")) for b in cols_l] for a in rows_l]
    return {"rows": rows_l, "cols": cols_l, "costs": costs}


def first_binding(messages: list[str]) -> dict[str, tuple[str, str]]:
    """``{action: (demo label, ...)}`` of the first ``binding:`` message of a trial, e.g.
    ``{"pick mug_0": "mug_handle_pick", "insert mug_0 cabinet": "mug_cabinet_insert"}``."""
    for m in messages:
        if m.startswith("binding: "):
            body = m[len("binding: ") :].rsplit(" (cost", 1)[0]
            out = {}
            for part in body.split(", "):
                action, _, label = part.partition(" <- ")
                out[action.strip()] = label.strip()
            return out
    return {}


def _pairing(rows: list[dict[str, Any]]) -> dict[str, tuple[int, int]]:
    """method -> (trials whose first binding picks the cabinet's mug by the handle and the bin's by the
    rim, TableClearHard trials with a binding)."""
    out: dict[str, list[bool]] = defaultdict(list)
    for r in rows:
        if r["task"] != "TableClearHard" or float(r.get("noise_cm", 0.0)) != 0.0:
            continue
        b = first_binding(r.get("messages", []))
        if not b:
            continue
        grasp = {a.split()[1]: lab for a, lab in b.items() if a.startswith("pick ")}
        ok = True
        for a in b:
            words = a.split()
            if len(words) == 3 and words[2] == "cabinet":
                ok &= "handle" in grasp.get(words[1], "")
            elif len(words) == 3 and words[2] == "bin":
                ok &= "rim" in grasp.get(words[1], "")
        out[r["method"]].append(ok)
    return {m: (sum(v), len(v)) for m, v in out.items()}


def _corrections(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """task -> method -> correction -> ``{"fired": f, "taken": f, "skills": n}``: the fraction of the
    planned skills (steps of trials without noise whose lines carry ``corrections_used``) on which each
    correction fired and was taken."""
    counts: dict[tuple[str, str], dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    skills: dict[tuple[str, str], int] = defaultdict(int)
    for r in rows:
        if float(r.get("noise_cm", 0.0)) != 0.0 or not r.get("corrections_used"):
            continue
        key = (str(r["task"]), str(r["method"]))
        for step in r["corrections_used"]:
            skills[key] += 1
            for name, use in step.get("corrections", {}).items():
                c = counts[key][name]
                c[0] += bool(use.get("fired"))
                c[1] += bool(use.get("taken"))
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for (task, method), n in skills.items():
        out.setdefault(task, {})[method] = {
            name: {"fired": fired / n, "taken": taken / n, "skills": n}
            for name, (fired, taken) in sorted(counts[(task, method)].items())
        }
    return out


def _ordered_methods(methods: set[str]) -> list[str]:
    """The methods of the tables, in the paper's order (as the main table: other names are left out)."""
    return [m for m in METHOD_ORDER if m in methods]


def _ordered_tasks(tasks: set[str]) -> list[str]:
    return [t for t in TASKS if t in tasks] + sorted(tasks - set(TASKS))


def results_table(figures: Mapping[str, Any]) -> list[str]:
    """The README's success table (Markdown lines) from report figures (``build_report``'s, or
    ``docs/results.json``): a row per method, a column per benchmark task, ``successes/trials`` per cell,
    the paper's Table 2 row for ``ours`` below it, then one line per problem outside the five tasks."""
    success, trials = figures.get("success", {}), figures.get("trials", {})
    tasks = [t for t in TASKS if t in success]
    methods = _ordered_methods({m for t in tasks for m in success[t]})

    def cell(t: str, m: str) -> str:
        rate, n = success.get(t, {}).get(m), trials.get(t, {}).get(m)
        if rate is None:
            return "-"
        return f"{round(rate * n)}/{n}" if n else f"{rate:.2f}"

    trial_counts = sorted({n for t in tasks for n in trials.get(t, {}).values()})
    lines = [
        f"`nodtamp eval`, {'/'.join(map(str, trial_counts)) or 'N'} trials a cell; successes / trials "
        "(`nodtamp report` writes this block from `docs/results.json`).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for m in reversed(methods):  # ours first, then the ablations and baselines as the paper lists them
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
    cells: dict[tuple[str, str], list[bool]] = defaultdict(list)
    noise: dict[float, list[bool]] = defaultdict(list)
    for r in rows:
        n = float(r.get("noise_cm", 0.0))
        if n == 0.0:
            cells[(r["task"], r["method"])].append(bool(r["success"]))
        if str(r["task"]).endswith(NOISE_PROBLEM) and r["method"] == "ours":
            noise[n].append(bool(r["success"]))
    figures: dict[str, Any] = {"success": {}, "trials": {}, "noise": {}, "runtime": {}}
    tasks = [t for t in TASKS if any(k[0] == t for k in cells)] + sorted(
        {k[0] for k in cells if k[0] not in TASKS}
    )
    methods = [m for m in METHOD_ORDER if any(k[1] == m for k in cells)]
    lines = ["# Results", ""]
    if command:
        lines += ["Made by:", "", "```bash", command, "```", ""]
    lines += [
        f"{len(rows)} trials from `{results_dir}`. Each cell: our success rate (successes/trials) and, in "
        "brackets, the paper's Table 2 figure. Trials run on the 9 held-out mugs, seeds 0..N-1.",
        "",
        "| task | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for t in tasks:
        cols = []
        for m in methods:
            got = cells.get((t, m))
            paper = PAPER_TABLE.get(t, {}).get(m)
            ps = f" ({paper:.2f})" if paper is not None else ""
            if got:
                rate = sum(got) / len(got)
                figures["success"].setdefault(t, {})[m] = rate
                figures["trials"].setdefault(t, {})[m] = len(got)
                cols.append(f"{rate:.2f} ({sum(got)}/{len(got)}){ps}")
            else:
                cols.append(f"-{ps}")
        lines.append(f"| {t} | " + " | ".join(cols) + " |")
    lines.append("")

    # Runtime by stage.
    ours = [r for r in rows if r["method"] == "ours" and float(r.get("noise_cm", 0.0)) == 0.0] or rows
    lines += ["## Runtime by stage (median seconds, method `ours`)", ""]
    lines += ["| stage | median s | max s |", "|---|---|---|"]
    for st in STAGES:
        vals = [r["timings"][st] for r in ours if st in r.get("timings", {})]
        if vals:
            figures["runtime"][st] = float(np.median(vals))
            lines.append(f"| {st} | {np.median(vals):.2f} | {np.max(vals):.2f} |")
    _plot_time(ours, out.parent / "time_vs_length.png")
    lines += ["", "![planning time vs trajectory length](time_vs_length.png)", ""]

    # Failure stages.
    stages = defaultdict(int)
    for r in ours:
        if not r["success"]:
            stages[r.get("failure_stage") or "execution"] += 1
    if stages:
        lines += ["## Where `ours` failed", "", "| stage | trials |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(stages.items())] + [""]

    if len(noise) > 1:
        lines += ["## Noise sweep (`ours`, first ToolHang stage)", "", "| sigma (cm) | success |", "|---|---|"]
        for n in sorted(noise):
            figures["noise"][f"{n:g}"] = sum(noise[n]) / len(noise[n])
            lines.append(f"| {n:g} | {sum(noise[n])}/{len(noise[n])} |")
        _plot_noise({k: (sum(v), len(v)) for k, v in noise.items()}, out.parent / "success_vs_noise.png")
        lines += ["", "![success vs noise](success_vs_noise.png)", ""]

    lines += _provenance(rows)

    pairing = _pairing(rows)
    if pairing:
        lines += [
            "## TableClearHard pairing",
            "",
            "The first binding of each trial: does the mug inserted into the cabinet get the handle grasp and the "
            "mug placed in the bin the rim grasp (the only pairing whose demos fit together)?",
            "",
            "| method | paired as demonstrated | trials |",
            "|---|---|---|",
        ]
        for m in [m for m in METHOD_ORDER if m in pairing]:
            ok, n = pairing[m]
            figures.setdefault("pairing", {})[m] = {"paired": ok, "trials": n}
            lines.append(f"| {m} | {ok} | {n} |")
        lines.append("")

    table = _heatmap_table(rows)
    if table is not None:
        _plot_heatmap(table, out.parent / "compatibility_heatmap.png")
        lines += ["## TableClearHard compatibility", "", "![compatibility heatmap](compatibility_heatmap.png)", ""]

    corrections = _corrections(rows)
    if corrections:
        figures["corrections"] = corrections
        lines += [
            "## Corrections outside the paper",
            "",
            "The fraction of planned skills on which each correction fired (its condition held) and was taken "
            "(its result replaced the paper's), from the trials' `corrections_used`.",
            "",
            "| task | method | correction | fired | taken | skills |",
            "|---|---|---|---|---|---|",
        ]
        for t in _ordered_tasks(set(corrections)):
            for m in _ordered_methods(set(corrections[t])):
                for name, c in corrections[t][m].items():
                    lines.append(f"| {t} | {m} | {name} | {c['fired']:.2f} | {c['taken']:.2f} | {c['skills']} |")
        lines.append("")
    out.write_text("\n".join(lines) + "\n")
    if json_path is not None:
        Path(json_path).write_text(json.dumps(figures, indent=1) + "\n")
    if readme is not None:
        update_results_block(readme, figures)
    return figures
