"""PDDL emission: constraint symbols from NDF-feature clustering, operators, the checked-in domain."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import DemoFormatError, PDDLError, UnknownNameError
from nodtamp.planning.domain import load_domain
from nodtamp.planning.domain_spec import DomainSpec
from nodtamp.planning.emit import (
    DEFAULT_SYMBOL_THRESHOLD,
    build_domain,
    constraint_groups,
    emit_domain,
    format_distance_table,
)
from nodtamp.planning.up import domain_pddl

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
    "pick-bowl": ("pick", ("bowl",), ("bowl_rim_pick",)),
    "stack-bowl-bowl": ("stack", ("bowl", "bowl"), ("bowl_stack",)),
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
    assert set(domain.categories) == {"mug", "bin", "cabinet", "stand", "frame", "tool", "bowl"}
    assert domain.operator("stack-bowl-bowl").relation == "stacked"  # a relation only the bowl demo adds
    assert all(domain.is_subtype(c, "item") for c in domain.categories)
    assert domain.is_subtype("mug-grasp", "grasp") and not domain.is_subtype("mug", "grasp")
    with pytest.raises(UnknownNameError, match="pick-mug"):
        domain.operator("pick-cup")


def test_checked_in_domain_is_current(domain):
    """Regenerate and compare: fails when demos, symbolic.json or emission changed without
    `nodtamp emit-domain domains/tabletop`."""
    assert (DOMAIN_DIR / "domain.pddl").read_text() == domain_pddl(domain), "run `nodtamp emit-domain domains/tabletop`"
    assert (DOMAIN_DIR / "domain.json").read_text() == domain.to_json(), "run `nodtamp emit-domain domains/tabletop`"


def test_load_domain_round_trip(domain):
    loaded = load_domain(DOMAIN_DIR)
    assert loaded.to_dict() == domain.to_dict()
    assert domain_pddl(loaded) == domain_pddl(domain)


def test_threshold_controls_symbols(library):
    spec = DomainSpec.load(DOMAIN_DIR)
    merged = emit_domain(library, spec, threshold=2.0)
    assert len(merged.grasp_symbols("mug")) == 1
    assert "(= ?g_mug" not in domain_pddl(merged)  # one symbol: nothing to restrict
    assert len(emit_domain(library, spec, threshold=0.6).grasp_symbols("mug")) == 2


def test_new_skill_type_needs_a_relation_in_symbolic_json(library):
    d = json.loads((DOMAIN_DIR / "symbolic.json").read_text())
    del d["relations"]["hang"]
    spec = DomainSpec.from_dict(d, path="my/symbolic.json")
    # The demo file, the skill and the one line to add.
    pattern = r"tool_hang\.npz: skill 'tool_hang' is of type 'hang', which my/symbolic\.json .*\"hang\": \"on\""
    with pytest.raises(DemoFormatError, match=pattern):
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
