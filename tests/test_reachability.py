"""Relaxed reachability (delete relaxation): which goal atoms a problem can reach, and why not."""

from __future__ import annotations

from pathlib import Path

from nodtamp.planning.problem import parse_problem
from nodtamp.planning.reachability import explain_unreachable, format_atom, relaxed_reachability
from nodtamp.planning.scene_spec import SceneSpec
from nodtamp.planning.skeleton import GroundAction

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

TCH = """(define (problem tch_variant)
  (:domain tabletop)
  (:objects mug_0 mug_1 - mug cabinet - cabinet bin - bin)
  (:init {init})
  (:goal (and {goal})))
"""


def _variant(domain, goal, init="(handempty)"):
    spec = SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")
    return parse_problem(TCH.format(init=init, goal=goal), "variant.pddl", spec, domain)


def test_unreachable_because_of_a_precondition(domain):
    p = _variant(domain, "(holding mug_0 g_mug_0)", init="")  # no (handempty): the hand never frees
    r = relaxed_reachability(domain, p)
    assert not r.ok and r.unreachable == (("holding", "mug_0", "g_mug_0"),)
    assert "(pick-mug mug_0 g_mug_0) needs (handempty), never reached" in r.reasons[0]


def test_reachable_goal_and_a_blocked_achiever(domain):
    p = _variant(domain, "(in mug_0 bin)")
    r = relaxed_reachability(domain, p)
    assert r.ok and ("handempty",) in r.reached and explain_unreachable(domain, p) is None
    picks = [GroundAction("pick-mug", "pick", ("mug_0",), (s.name,)) for s in domain.grasp_symbols("mug")]
    r = relaxed_reachability(domain, p, blocked=picks)
    assert r.unreachable == (("in", "mug_0", "bin"),)
    assert "is added only by" in r.reasons[0] and "(blocked)" in r.reasons[0]
    assert format_atom(("in", "mug_0", "bin")) == "(in mug_0 bin)"
