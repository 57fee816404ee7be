"""Skills benchmark (nodtamp.bench.skills): the insertion section on one real MugInsertion scene (adapt, plan,
execute, judge), and sections rerun alone."""

from __future__ import annotations

import json
import math

import pytest

from nodtamp.bench import skills as skills_bench
from nodtamp.errors import UnknownNameError
from nodtamp.skills import AdaptSettings, default_model_provider
from nodtamp.solve import FAST_ADAPT


def test_insert_section_reports_success_and_the_planned_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the problem and demos are found from any working directory
    fast = AdaptSettings(n_starts=FAST_ADAPT.n_starts, iters=FAST_ADAPT.iters, refine_iters=FAST_ADAPT.refine_iters)
    out = skills_bench._insert(default_model_provider, fast, range(1))
    (trial,) = out["per_trial"]
    # Seed 0 (mug_test_00) is stowed by solve at these settings; the ground truth judged it.
    assert out["trials"] == 1 and out["success"] == 1 and trial["success"], trial["message"]
    for key in ("planned_error_mm", "planned_error_deg", "planned_yaw_error_deg"):
        assert math.isfinite(trial[key]) and out[key] == pytest.approx(abs(trial[key]))
    assert 0.0 <= trial["planned_error_deg"] <= 180.0 and abs(trial["planned_yaw_error_deg"]) <= 180.0


def test_sections_rerun_only_those_and_keep_the_rest(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)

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
