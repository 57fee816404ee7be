"""`nodtamp bench planning`: stage timings of real plans, written as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nodtamp.bench.planning import STAGES, run_planning_benchmark
from nodtamp.errors import InvalidInputError

ROOT = Path(__file__).resolve().parents[1]


def test_planning_benchmark_figures(tmp_path):
    out = tmp_path / "planning.json"
    figs = run_planning_benchmark(ROOT / "problems" / "mug_picking.pddl", seeds=1, threads=1, json_path=out,
                                  progress=False)
    assert json.loads(out.read_text()) == json.loads(json.dumps(figs))
    (t,) = figs["trials"]
    assert t["status"] == "SOLVED" and len(t["chosen_demos"]) == 1  # seed 0 of MugPicking plans
    assert set(t["timings"]) == set(STAGES)
    # the total covers the stages (it also holds the bookkeeping between them)
    assert t["timings"]["planning_total"] >= sum(t["timings"][k] for k in STAGES[:-1]) - 0.01
    assert figs["planning_total_s"]["median"] == t["timings"]["planning_total"]


def test_bad_counts():
    with pytest.raises(InvalidInputError, match="seeds"):
        run_planning_benchmark(seeds=0)
