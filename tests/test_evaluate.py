"""Evaluation trials: a real MugPicking trial as a JSONL line, resume, bad names."""

from __future__ import annotations

import pytest

from nodtamp.errors import UnknownNameError
from nodtamp.evaluate import problem_path, read_results, run_trials


def test_trial_line_and_resume(tmp_path):
    out = tmp_path / "r.jsonl"
    rows = run_trials("MugPicking", "ours", 1, out, seed=2, progress=False)
    (r,) = rows
    assert r["task"] == "MugPicking" and r["method"] == "ours" and r["seed"] == 2
    assert set(r) >= {"objects", "status", "success", "failure_stage", "skeleton", "chosen_demos", "timings"}
    assert r["skeleton"] == ["pick mug"]
    assert r["objects"]["mug"].startswith("mug_test")
    assert (r["failure_stage"] is None) == r["success"]
    # A rerun finds the trial done and runs nothing; a truncated line (interrupted run) is ignored.
    with out.open("a") as f:
        f.write('{"task": "MugPick')
    again = run_trials("MugPicking", "ours", 1, out, seed=2, progress=False)
    assert [a["timings"] for a in again] == [r["timings"]]
    assert len(read_results(out)) == 1


def test_bad_names():
    with pytest.raises(UnknownNameError, match="MugPicking"):
        problem_path("MugPickin")
    with pytest.raises(UnknownNameError, match="ours"):
        run_trials("MugPicking", "best", 1, "unused.jsonl")
