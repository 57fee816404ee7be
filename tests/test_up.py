"""The emitted domain as unified-planning objects and as PDDL text (unified-planning's writer)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from nodtamp.errors import PDDLError
from nodtamp.planning.up import UPDomain, domain_pddl

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_DIR = ROOT / "domains" / "tabletop"


def test_pddl_text_has_constants_restrictions_and_blocking(domain):
    text = domain_pddl(domain)
    assert "(domain tabletop-domain)" in text
    assert "g_mug_0 g_mug_1 - mug-grasp" in text and "g_tool_0 - tool-grasp" in text
    handle = domain.symbol_of("mug_handle_pick", "eff")
    assert f"(= ?g_mug {handle})" in text
    assert "(not (blocked-insert-mug-cabinet ?held_mug ?target_cabinet ?g_mug))" in text
    assert "(:action hang-tool-frame" in text and "(in ?target_frame ?st)" in text


def test_emission_does_not_depend_on_hash_seed():
    code = (
        "from nodtamp.planning.domain import load_domain; from nodtamp.planning.up import domain_pddl; "
        "print(domain_pddl(load_domain('domains/tabletop')), end='')"
    )
    outs = []
    for seed in ("1", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        outs.append(r.stdout)
    assert outs[0] == outs[1] == (DOMAIN_DIR / "domain.pddl").read_text()


def test_actions_mirror_the_operators(domain):
    up = UPDomain(domain)
    assert list(up.actions) == [op.name for op in domain.operators]
    assert set(up.constants) == {s.name for s in domain.grasp_symbols()}
    pick = up.actions["pick-mug"]
    assert [p.name for p in pick.parameters] == ["obj_mug", "g_mug"]
    problem = up.new_problem("p")
    assert {f.name for f in problem.fluents} == {n for n, _ in domain.predicates}
    assert UPDomain(domain).domain_pddl() == domain_pddl(domain) == (DOMAIN_DIR / "domain.pddl").read_text()


def test_conditions_from_text_name_the_bad_token(domain):
    up = UPDomain(domain)
    pick = up.actions["pick-mug"]
    scope = {"obj": pick.parameters[0], "g": pick.parameters[1]}
    assert str(up.condition_from_text("(holding ?obj ?g)", scope)) == "holding(obj_mug, g_mug)"
    with pytest.raises(PDDLError, match=r"unknown predicate; valid predicates: handempty, holding.* at 'inside'"):
        up.condition_from_text("(inside ?obj ?g)", scope)
    with pytest.raises(PDDLError, match=r"unbound variable; in scope: \?obj, \?g at '\?t'"):
        up.condition_from_text("(holding ?obj ?t)", scope)
    with pytest.raises(PDDLError, match=r"'not' takes 1 argument\(s\), got 2"):
        up.condition_from_text("(not (handempty) (handempty))", scope)
