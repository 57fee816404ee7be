"""PDDL emission: constraint symbols from NDF-feature clustering, operators, the checked-in domain."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import PDDLError, UnknownNameError
from nodtamp.planning.domain import (
    DEFAULT_SYMBOL_THRESHOLD,
    DomainSpec,
    build_domain,
    candidate_labels,
    constraint_groups,
    emit_domain,
    format_distance_table,
    load_domain,
)
from nodtamp.planning.skeleton import GroundAction

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_DIR = ROOT / "domains" / "tabletop"

OPERATORS = {
    "pick-frame": ("pick", ("frame",), ("frame_pick",)),
    "insert-frame-stand": ("insert", ("frame", "stand"), ("frame_stand_insert",)),
    "pick-mug": ("pick", ("mug",), ("mug_handle_pick", "mug_rim_pick")),
    "insert-mug-cabinet": ("insert", ("mug", "cabinet"), ("mug_cabinet_insert",)),
    "place-mug-bin": ("place", ("mug", "bin"), ("mug_bin_place",)),
    "pick-tool": ("pick", ("tool",), ("tool_pick",)),
    "hang-tool-frame": ("hang", ("tool", "frame"), ("tool_hang",)),
}


@pytest.fixture(scope="module")
def library():
    from nodtamp.skills import SkillLibrary

    return SkillLibrary.from_domain(DOMAIN_DIR)  # features are cached in domains/tabletop/.cache


@pytest.fixture(scope="module")
def domain(library):
    return build_domain(DOMAIN_DIR, library=library)


def test_gripper_mug_distance_matrix_separates_handle_and_rim(library):
    groups = {g.pair: g for g in constraint_groups(library)}
    g = groups[("gripper", "mug")]
    print("\n" + format_distance_table(g))
    idx = {m[:2]: i for i, m in enumerate(g.members)}
    h_pick, h_ins = idx[("mug_handle_pick", "eff")], idx[("mug_cabinet_insert", "pre")]
    r_pick, r_place = idx[("mug_rim_pick", "eff")], idx[("mug_bin_place", "pre")]
    D = g.distances
    assert D[h_pick, h_ins] < DEFAULT_SYMBOL_THRESHOLD and D[r_pick, r_place] < DEFAULT_SYMBOL_THRESHOLD
    for a in (h_pick, h_ins):
        for b in (r_pick, r_place):
            assert D[a, b] > 2 * DEFAULT_SYMBOL_THRESHOLD
    assert np.allclose(D, D.T)
    assert g.symbols[h_pick] == g.symbols[h_ins] != g.symbols[r_pick] == g.symbols[r_place]


def test_handle_and_rim_grasps_are_distinct_symbols(domain):
    handle = domain.symbol_of("mug_handle_pick", "eff")
    rim = domain.symbol_of("mug_rim_pick", "eff")
    assert handle != rim
    assert domain.symbol_of("mug_cabinet_insert", "pre") == handle
    assert domain.symbol_of("mug_bin_place", "pre") == rim
    assert {s.name for s in domain.grasp_symbols("mug")} == {handle, rim}
    assert domain.symbol(handle).pddl_type == "mug-grasp" and domain.symbol(handle).is_grasp
    assert set(domain.symbol(handle).members) == {("mug_handle_pick", "eff", 0), ("mug_cabinet_insert", "pre", 0)}


def test_operators_and_types(domain):
    assert {op.name: (op.skill, op.categories, op.labels) for op in domain.operators} == OPERATORS
    ins = domain.operator("insert-mug-cabinet")
    assert ins.relation == "in" and ins.mode == "object-object"
    assert ins.parameters == (("held_mug", "mug"), ("target_cabinet", "cabinet"), ("g_mug", "mug-grasp"))
    assert ins.grasp_symbols == (domain.symbol_of("mug_handle_pick", "eff"),)
    assert domain.operator("hang-tool-frame").relation == "on"
    assert domain.operator("pick-mug").relation == "holding"
    assert set(domain.operator("pick-mug").grasp_symbols) == {s.name for s in domain.grasp_symbols("mug")}
    assert domain.operator("hang-tool-frame").conditions == ("(exists (?st - stand) (in ?target ?st))",)
    assert set(domain.categories) == {"mug", "bin", "cabinet", "stand", "frame", "tool"}
    assert all(domain.is_subtype(c, "item") for c in domain.categories)
    assert domain.is_subtype("mug-grasp", "grasp") and not domain.is_subtype("mug", "grasp")
    with pytest.raises(UnknownNameError, match="pick-mug"):
        domain.operator("pick-bowl")


def test_pddl_text_has_constants_restrictions_and_blocking(domain):
    text = domain.to_pddl()
    assert "(domain tabletop-domain)" in text
    assert "g_mug_0 g_mug_1 - mug-grasp" in text and "g_tool_0 - tool-grasp" in text
    handle = domain.symbol_of("mug_handle_pick", "eff")
    assert f"(= ?g_mug {handle})" in text
    assert "(not (blocked-insert-mug-cabinet ?held_mug ?target_cabinet ?g_mug))" in text
    assert "(:action hang-tool-frame" in text and "(in ?target_frame ?st)" in text


def test_checked_in_domain_is_current(domain):
    """Regenerate and compare: fails when demos, symbolic.json or emission changed without
    `nodtamp emit-domain domains/tabletop`."""
    assert (DOMAIN_DIR / "domain.pddl").read_text() == domain.to_pddl(), "run `nodtamp emit-domain domains/tabletop`"
    assert (DOMAIN_DIR / "domain.json").read_text() == domain.to_json(), "run `nodtamp emit-domain domains/tabletop`"


def test_load_domain_round_trip(domain):
    loaded = load_domain(DOMAIN_DIR)
    assert loaded.to_dict() == domain.to_dict()
    assert loaded.to_pddl() == domain.to_pddl()


def test_emission_does_not_depend_on_hash_seed():
    code = "from nodtamp.planning.domain import load_domain; print(load_domain('domains/tabletop').to_pddl(), end='')"
    outs = []
    for seed in ("1", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        outs.append(r.stdout)
    assert outs[0] == outs[1] == (DOMAIN_DIR / "domain.pddl").read_text()


def test_threshold_controls_symbols(library):
    spec = DomainSpec.load(DOMAIN_DIR)
    merged = emit_domain(library, spec, threshold=2.0)
    assert len(merged.grasp_symbols("mug")) == 1
    assert "(= ?g_mug" not in merged.to_pddl()  # one symbol: nothing to restrict
    assert len(emit_domain(library, spec, threshold=0.6).grasp_symbols("mug")) == 2


def test_candidate_labels(domain):
    handle = domain.symbol_of("mug_handle_pick", "eff")
    rim = domain.symbol_of("mug_rim_pick", "eff")
    assert candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (handle,))) == ("mug_handle_pick",)
    assert candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (rim,))) == ("mug_rim_pick",)
    both = candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (rim,)), use_symbols=False)
    assert both == ("mug_handle_pick", "mug_rim_pick")
    act = GroundAction("insert-mug-cabinet", "insert", ("m", "c"), (handle,))
    assert candidate_labels(domain, act) == ("mug_cabinet_insert",)
    assert domain.candidates("insert-mug-cabinet", rim) == ()


def test_new_skill_type_needs_a_relation_in_symbolic_json(library):
    d = json.loads((DOMAIN_DIR / "symbolic.json").read_text())
    del d["relations"]["hang"]
    spec = DomainSpec.from_dict(d, path="my/symbolic.json")
    with pytest.raises(UnknownNameError, match=r"my/symbolic\.json.*'hang'"):
        emit_domain(library, spec)


def test_bad_hand_written_condition_names_file_and_line(library, tmp_path):
    d = json.loads((DOMAIN_DIR / "symbolic.json").read_text())
    d["preconditions"][1]["condition"] = "(exists (?st - stand) (inside ?target ?st))"
    p = tmp_path / "symbolic.json"
    p.write_text(json.dumps(d, indent=1))
    line = next(i for i, ln in enumerate(p.read_text().splitlines(), 1) if "inside" in ln)
    pattern = rf"symbolic\.json:{line}: unknown predicate.*valid predicates: .*holding.* at 'inside'"
    with pytest.raises(PDDLError, match=pattern):
        emit_domain(library, DomainSpec.load(p))
    d["preconditions"][1]["condition"] = "(exists (?st - stand) (in ?target ?st)"
    p.write_text(json.dumps(d, indent=1))
    with pytest.raises(PDDLError, match="unbalanced parentheses"):
        emit_domain(library, DomainSpec.load(p))


def test_cli_emit_domain_writes_both_files(tmp_path, capsys):
    from nodtamp.cli import main

    dst = tmp_path / "tabletop"
    shutil.copytree(DOMAIN_DIR / "demos", dst / "demos")
    shutil.copytree(DOMAIN_DIR / ".cache", dst / ".cache")
    shutil.copy(DOMAIN_DIR / "symbolic.json", dst / "symbolic.json")
    assert main(["emit-domain", str(dst)]) == 0
    out = capsys.readouterr().out
    assert "gripper-mug constraints (mug NDF)" in out and "wrote" in out
    assert (dst / "domain.pddl").read_text() == (DOMAIN_DIR / "domain.pddl").read_text()
    assert (dst / "domain.json").read_text() == (DOMAIN_DIR / "domain.json").read_text()
