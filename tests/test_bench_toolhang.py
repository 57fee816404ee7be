"""ToolHang adaptation benchmark on one real scene: the target heading brings the frame's arm to the demo's
relation, the registration fallback the hang's key pose, and the figures are written as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from nodtamp.bench import toolhang as toolhang_bench
from nodtamp.shapes import demo_toolhang
from nodtamp.skills import SkillLibrary

ROOT = Path(__file__).resolve().parents[1]


def test_demo_hang_relation_puts_the_ring_query_frame_near_the_hook(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the demos are found from any working directory
    hang = next(s for s in SkillLibrary.from_domain(ROOT / "domains/tabletop").skills if s.label == "tool_hang")
    T = toolhang_bench._demo_hang_relation(hang)
    _, frame, tool = demo_toolhang()
    # The query frame sits on the held tool (its cloud's centroid): within the tool's size of the hook.
    assert float(abs(T[:3, 3]).max()) < tool.handle_length + tool.ring_inner_radius + frame.arm_length


@pytest.mark.slow  # a full ToolHang solve per setting: minutes (make test-slow)
def test_one_seed_measures_the_heading_with_and_without_the_target_heading(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = toolhang_bench.run_toolhang_benchmark(seeds=1, json_path=tmp_path / "th.json")
    (r,) = out["per_seed"]
    for key in ("arm_heading_deg", "arm_heading_deg_no_heading", "tip_error_mm", "key_error_mm",
                "key_error_deg", "key_error_mm_no_fallback", "key_error_deg_no_fallback", "field_loss"):
        assert math.isfinite(r[key]), key
    # Seed 0: the field alone leaves the arm ~30 deg off the demo's relation; the target heading fixes it.
    assert abs(r["arm_heading_deg"]) < 10.0 < abs(r["arm_heading_deg_no_heading"])
    # The hang on the frame's cloud seen lying, moved into the stand: the field fails (distance > 0.6) and the
    # registration fallback brings the key pose back (seed 0: 84 mm -> 8 mm).
    assert r["field_loss"] > 0.6 and r["key_error_mm"] < 20.0 < r["key_error_mm_no_fallback"]
    assert json.loads((tmp_path / "th.json").read_text())["per_seed"][0]["seed"] == 0


def test_the_default_contact_region_uses_the_domain_library():
    from nodtamp.planning.problem import load_problem
    from nodtamp.skills.skill import SkillConfig

    problem = load_problem(ROOT / "problems/tool_hang.pddl")
    assert toolhang_bench._library(problem, SkillConfig().contact_radius).config == SkillConfig()
    assert toolhang_bench._library(problem, 0.1).config.contact_radius == 0.1


@pytest.mark.slow  # two ToolHang adaptations with the full SE(3) search: about a minute (make test-slow)
def test_paper_answers_measure_the_peg_tip_and_the_hang(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = toolhang_bench.paper_answers(seeds=1)
    (r,) = out["per_seed"]
    assert r["seed"] == 0 and 0 <= r["tip_radial_mm"] <= r["tip_mm"] and 0 <= r["hang_deg"] <= 180
    assert out["median"]["hang_mm"] == r["hang_mm"] and out["contact_radius"] == 0.05
