"""The full results run: its cells, their files and commands, and the one-commit rule."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from nodtamp.campaign import BASELINES, NOISE_SIGMAS_CM, Cell, cell_status, full_run_cells, run_campaign, suite_problems
from nodtamp.errors import InvalidInputError
from nodtamp.evaluate import PROBLEM_OF_TASK

ROOT = Path(__file__).resolve().parents[1]


def test_the_cells_cover_every_results_key_in_priority_order():
    cells = full_run_cells(ROOT / "problems")
    files = [c.file_name for c in cells]
    assert len(files) == len(set(files))  # one file per cell
    tasks = list(PROBLEM_OF_TASK)
    # ours and ours-paper first, then the baselines, then everything else.
    assert {(c.task, c.method) for c in cells[:10]} == {(t, m) for t in tasks for m in ("ours", "ours-paper")}
    assert {(c.task, c.method) for c in cells[10:35]} == {(t, m) for t in tasks for m in BASELINES}
    assert {c.task for c in cells if c.replan == 3} >= set(tasks) | set(suite_problems(ROOT / "problems"))
    assert {c.task for c in cells if c.grasp_mode == "friction"} == set(tasks)
    assert {c.task for c in cells if c.layouts == "reach"} == set(tasks)
    stage1 = [c.noise_cm for c in cells if c.task.endswith("tool_hang_stage1.pddl")]
    assert stage1 == list(NOISE_SIGMAS_CM)
    # TableClearHard's sigma-0 trials are its ours cell: the sweep adds only the noisy ones.
    assert [c.noise_cm for c in cells if c.task == "TableClearHard" and c.noise_cm] == list(NOISE_SIGMAS_CM[1:])


def test_the_suite_is_every_problem_but_the_tasks_and_the_noise_stage():
    suite = suite_problems(ROOT / "problems")
    names = {Path(p).name for p in suite}
    assert len(suite) >= 8 and not names & (set(PROBLEM_OF_TASK.values()) | {"tool_hang_stage1.pddl"})
    assert {"suite_four_mugs.pddl", "suite_unreachable_relation.pddl", "three_mugs.pddl"} <= names


def test_a_cell_names_its_file_and_the_eval_command_that_makes_it():
    cell = Cell("problems/tool_hang_stage1.pddl", "ours", noise_cm=0.05)
    assert cell.file_name == "tool_hang_stage1_ours_noise0.05.jsonl"
    assert cell.command(20, "results/full") == (
        "nodtamp eval --task problems/tool_hang_stage1.pddl --method ours --split report --trials 20 "
        "--noise-cm 0.05 --out results/full/tool_hang_stage1_ours_noise0.05.jsonl"
    )
    both = Cell("ToolHang", "ours", replan=3, grasp_mode="friction", layouts="reach")
    assert both.file_name == "ToolHang_ours_replan3_friction_reach-layouts.jsonl"
    assert "--replan 3 --grasp friction --layouts reach" in both.command()


def test_a_folder_of_another_commit_is_refused(tmp_path):
    (tmp_path / "COMMIT").write_text("0000000\n")
    with pytest.raises(InvalidInputError, match="ran at 0000000"):
        run_campaign(tmp_path, cells=[], allow_dirty=True, report=False)


def test_an_empty_selection_is_refused_and_nothing_runs(tmp_path):
    with pytest.raises(InvalidInputError, match="--only"):
        run_campaign(tmp_path, only="NoSuchTask", allow_dirty=True, report=False)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    assert (tmp_path / "COMMIT").read_text().strip() == head.stdout.strip()  # the folder is this commit's now
    status = cell_status(tmp_path)
    assert len(status) == len(full_run_cells()) and all(s["trials"] == 0 for s in status)
