"""Skills benchmark: the insertion section on one real MugInsertion scene (adapt, plan, execute, judge)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from nodtamp import skills_bench
from nodtamp.skills import AdaptSettings, default_model_provider

ROOT = Path(__file__).resolve().parents[1]


def test_insert_section_reports_success_and_the_planned_error(monkeypatch):
    monkeypatch.chdir(ROOT)  # the demos are read from domains/tabletop/demos
    from nodtamp.solve import FAST_ADAPT

    fast = AdaptSettings(n_starts=FAST_ADAPT[0], iters=FAST_ADAPT[1], refine_iters=FAST_ADAPT[2])
    out = skills_bench._insert(default_model_provider, fast, range(1))
    (trial,) = out["per_trial"]
    # Seed 0 (mug_test_00) is stowed by solve at these settings; the ground truth judged it.
    assert out["trials"] == 1 and out["success"] == 1 and trial["success"], trial["message"]
    for key in ("planned_error_mm", "planned_error_deg", "planned_yaw_error_deg"):
        assert math.isfinite(trial[key]) and out[key] == pytest.approx(abs(trial[key]))
    assert 0.0 <= trial["planned_error_deg"] <= 180.0 and abs(trial["planned_yaw_error_deg"]) <= 180.0


def test_sections_rerun_only_those_and_keep_the_rest(tmp_path, monkeypatch):
    import json

    from nodtamp.errors import UnknownNameError

    monkeypatch.chdir(ROOT)

    def no_weights(category):
        raise UnknownNameError("NDF category", category, [])

    out = tmp_path / "bench.json"
    out.write_text(json.dumps({"insert": {"success": 2, "trials": 9}}))
    res = skills_bench.run_skills_benchmark(out, model_provider=no_weights, sections=["rigid_copy"])
    saved = json.loads(out.read_text())
    assert saved == res and set(saved) == {"insert", "rigid_copy"}
    assert saved["insert"] == {"success": 2, "trials": 9} and "skipped" in saved["rigid_copy"]
    with pytest.raises(UnknownNameError, match="section.*valid choices"):
        skills_bench.run_skills_benchmark(out, sections=["grasp"])
