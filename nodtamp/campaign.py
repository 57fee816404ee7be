"""The full results run: every cell of the results table, at one commit, on the report seeds.

``nodtamp campaign --out results/full`` runs the cells of :func:`full_run_cells` one after the other
(each a ``nodtamp eval`` call: :func:`nodtamp.evaluate.run_trials` on the report seeds, resuming the
trials already in its file) and then writes ``REPORT.md`` and ``report.json`` into the folder
(``nodtamp report``). The cells, in the order they run (the ones a results table cannot do without first):

1. ``ours`` and ``ours-paper`` on the five benchmark tasks;
2. the baselines ``o-sr``, ``o-mp``, ``nsc``, ``ndf+``, ``mimicgen+`` on the five tasks;
3. ``ours --replan 3`` on the five tasks;
4. ``ours --replan 3`` on the problem suite (every ``problems/*.pddl`` that is neither a task's problem
   nor the noise sweep's first ToolHang stage);
5. ``ours --grasp friction`` on the five tasks (the grasp-physics ablation);
6. the depth-noise sweep of ``ours`` (sigma 0.05-0.2 cm on TableClearHard, whose sigma 0 is the cell of
   step 1; sigma 0-0.2 cm on ``problems/tool_hang_stage1.pddl``);
7. ``ours`` on layouts filtered by reach alone (``--layouts reach``) on the five tasks.

One commit: the folder's ``COMMIT`` file names the commit that ran its trials; a run from another commit,
or from a checkout with uncommitted changes to the package or the problems, is refused
(:class:`nodtamp.errors.InvalidInputError`), so every cell of one folder comes from the same code. A run
stopped at any point resumes where it stopped (a finished trial is one JSON line).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError

__all__ = [
    "BASELINES",
    "NOISE_SIGMAS_CM",
    "Cell",
    "full_run_cells",
    "run_campaign",
    "suite_problems",
]

TASKS = ("MugPicking", "MugInsertion", "TableClear", "TableClearHard", "ToolHang")
BASELINES = ("o-sr", "o-mp", "nsc", "ndf+", "mimicgen+")
#: Camera depth noise sigma of the sweep, centimetres.
NOISE_SIGMAS_CM = (0.0, 0.05, 0.1, 0.15, 0.2)
NOISE_TASKS = ("TableClearHard", "problems/tool_hang_stage1.pddl")
REPLAN = 3
TRIALS = 20


@dataclass(frozen=True)
class Cell:
    """One results cell: a method on a task (name or problem file) under one execution / scene variant."""

    task: str
    method: str
    replan: int = 0
    grasp_mode: str = "constraint"
    noise_cm: float = 0.0
    layouts: str = "all"

    def _settings(self) -> list[tuple[str, str]]:
        """(file-name suffix, ``nodtamp eval`` flag) of every setting that differs from the plain cell."""
        out = []
        if self.replan:
            out.append((f"_replan{self.replan}", f"--replan {self.replan}"))
        if self.grasp_mode != "constraint":
            out.append((f"_{self.grasp_mode}", f"--grasp {self.grasp_mode}"))
        if self.noise_cm:
            out.append((f"_noise{self.noise_cm:g}", f"--noise-cm {self.noise_cm:g}"))
        if self.layouts != "all":
            out.append((f"_{self.layouts}-layouts", f"--layouts {self.layouts}"))
        return out

    @property
    def file_name(self) -> str:
        """The cell's JSONL file in the campaign folder, e.g. ``TableClearHard_ours_replan3.jsonl``."""
        name = f"{Path(self.task).stem if self.task.endswith('.pddl') else self.task}_{self.method}"
        return name + "".join(suffix for suffix, _ in self._settings()) + ".jsonl"

    def command(self, trials: int = TRIALS, out_dir: str = "results/full") -> str:
        """The ``nodtamp eval`` command that makes this cell."""
        cmd = f"nodtamp eval --task {self.task} --method {self.method} --split report --trials {trials}"
        cmd += "".join(f" {flag}" for _, flag in self._settings())
        return cmd + f" --out {out_dir}/{self.file_name}"


def suite_problems(problems_dir: str | os.PathLike[str] = "problems") -> list[str]:
    """The problem files of the suite: every ``*.pddl`` in ``problems_dir`` that is not a benchmark task's
    problem nor the noise sweep's first ToolHang stage, sorted."""
    from nodtamp.evaluate import PROBLEM_OF_TASK

    skip = set(PROBLEM_OF_TASK.values()) | {"tool_hang_stage1.pddl"}
    return sorted(f"{Path(problems_dir).as_posix()}/{p.name}" for p in Path(problems_dir).glob("*.pddl")
                  if p.name not in skip)


def full_run_cells(problems_dir: str | os.PathLike[str] = "problems") -> list[Cell]:
    """Every cell of the results table, in the order the campaign runs them (module docstring)."""
    cells = [Cell(t, m) for t in TASKS for m in ("ours", "ours-paper")]
    cells += [Cell(t, m) for t in TASKS for m in BASELINES]
    cells += [Cell(t, "ours", replan=REPLAN) for t in TASKS]
    cells += [Cell(p, "ours", replan=REPLAN) for p in suite_problems(problems_dir)]
    cells += [Cell(t, "ours", grasp_mode="friction") for t in TASKS]
    cells += [Cell(t, "ours", noise_cm=n) for t in NOISE_TASKS for n in NOISE_SIGMAS_CM
              if n or t.endswith(".pddl")]
    cells += [Cell(t, "ours", layouts="reach") for t in TASKS]
    return cells


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _checked_commit(out_dir: Path, allow_dirty: bool) -> str:
    """The commit this checkout runs, after refusing a dirty package or a folder of another commit."""
    commit = _git("rev-parse", "--short", "HEAD")
    if commit is None:
        raise InvalidInputError("checkout", str(Path(__file__).resolve().parent), "a git checkout of nodtamp")
    dirty = _git("status", "--porcelain", "--", "nodtamp", "problems", "domains")
    if dirty and not allow_dirty:
        raise InvalidInputError(
            "checkout", f"{commit} with uncommitted changes ({dirty.splitlines()[0].strip()} ...)",
            "a clean checkout (commit first: the trials record the commit they ran), or --allow-dirty",
        )
    stamp = out_dir / "COMMIT"
    if stamp.exists() and stamp.read_text().strip() != commit:
        raise InvalidInputError(
            "campaign folder", f"{out_dir} (its trials ran at {stamp.read_text().strip()}, this checkout is "
            f"{commit})", "a new folder for this commit, or the checkout of the folder's commit",
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(commit + "\n")
    return commit


def run_campaign(
    out_dir: str | os.PathLike[str],
    *,
    cells: Sequence[Cell] | None = None,
    trials: int = TRIALS,
    workers: int = 2,
    only: str | None = None,
    allow_dirty: bool = False,
    report: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Run every cell (default :func:`full_run_cells`) not yet complete in ``out_dir``; returns
    ``{"commit", "cells": [{"file", "command", "successes", "trials"}], "figures"}`` (``figures``: the
    report's JSON, or None with ``report=False``). ``only``: run just the cells whose file name contains
    this text. ``workers``: local trial processes per cell."""
    from nodtamp.evaluate import run_trials

    out = Path(out_dir)
    commit = _checked_commit(out, allow_dirty)
    chosen = list(cells if cells is not None else full_run_cells())
    if only:
        chosen = [c for c in chosen if only in c.file_name]
        if not chosen:
            raise InvalidInputError("--only", only, "text in a cell's file name, e.g. ToolHang or replan3")
    done = []
    for cell in chosen:
        rows = run_trials(
            cell.task, cell.method, trials, out / cell.file_name, split="report", workers=workers,
            noise_cm=cell.noise_cm, replan=cell.replan, grasp_mode=cell.grasp_mode, layouts=cell.layouts,
            progress=progress,
        )
        done.append({"file": cell.file_name, "command": cell.command(trials, out.as_posix()),
                     "successes": sum(bool(r["success"]) for r in rows), "trials": len(rows)})
    figures = None
    if report:
        from nodtamp.report import build_report

        figures = build_report(out, out / "REPORT.md", out / "report.json",
                               command=f"nodtamp report {out.as_posix()} --out {out.as_posix()}/REPORT.md")
    return {"commit": commit, "cells": done, "figures": figures}


def cell_status(out_dir: str | os.PathLike[str], cells: Sequence[Cell] | None = None) -> list[dict[str, Any]]:
    """Per cell: its file, how many trials the folder holds and their successes (``--list``)."""
    from nodtamp.evaluate import read_results

    out = Path(out_dir)
    rows = []
    for cell in cells if cells is not None else full_run_cells():
        lines = read_results(out / cell.file_name)
        rows.append({**dataclasses.asdict(cell), "file": cell.file_name, "trials": len(lines),
                     "successes": sum(bool(r["success"]) for r in lines)})
    return rows
