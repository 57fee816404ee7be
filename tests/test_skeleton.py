"""Skeletons from real unified-planning planners (SymK top-k, Fast Downward), blocking, explanations."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from nodtamp.errors import NodTampError, UnknownNameError
from nodtamp.planning.domain import candidate_labels
from nodtamp.planning.problem import load_problem, parse_problem
from nodtamp.planning.reachability import explain_unreachable
from nodtamp.planning.scene_spec import SceneSpec
from nodtamp.planning.skeleton import GroundAction, NoSkeletonError, SkeletonGenerator

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

TCH = """(define (problem tch_variant)
  (:domain tabletop)
  (:objects mug_0 mug_1 - mug cabinet - cabinet bin - bin)
  (:init {init})
  (:goal (and {goal})))
"""


@pytest.fixture(scope="module")
def tch(domain):
    return load_problem(PROBLEMS / "table_clear_hard.pddl", domain=domain)


def _variant(domain, goal, init="(handempty)"):
    spec = SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")
    return parse_problem(TCH.format(init=init, goal=goal), "variant.pddl", spec, domain)


def test_table_clear_hard_pairs_handle_with_cabinet_and_rim_with_bin(domain, tch):
    gen = SkeletonGenerator(domain, tch)
    sk = gen.next()
    handle = domain.symbol_of("mug_handle_pick", "eff")
    rim = domain.symbol_of("mug_rim_pick", "eff")
    assert len(sk) == 4
    steps = {str(a): a for a in sk}
    assert set(steps) == {"pick mug_0", "insert mug_0 cabinet", "pick mug_1", "place mug_1 bin"}
    assert steps["pick mug_0"].symbols == steps["insert mug_0 cabinet"].symbols == (handle,)
    assert steps["pick mug_1"].symbols == steps["place mug_1 bin"].symbols == (rim,)
    order = [str(a) for a in sk]
    assert order.index("pick mug_0") + 1 == order.index("insert mug_0 cabinet")
    assert order.index("pick mug_1") + 1 == order.index("place mug_1 bin")
    assert candidate_labels(domain, steps["pick mug_0"]) == ("mug_handle_pick",)
    assert candidate_labels(domain, steps["pick mug_1"]) == ("mug_rim_pick",)


def test_fast_downward_gives_the_same_pairing(domain, tch):
    sk = SkeletonGenerator(domain, tch, planner="fast-downward").next()
    handle = domain.symbol_of("mug_handle_pick", "eff")
    assert {a.operator: a.symbols for a in sk if a.objects[0] == "mug_0"} == {
        "pick-mug": (handle,),
        "insert-mug-cabinet": (handle,),
    }


def test_tool_hang_inserts_the_frame_before_hanging(domain):
    p = load_problem(PROBLEMS / "tool_hang.pddl", domain=domain)
    sk = SkeletonGenerator(domain, p).next()
    order = [str(a) for a in sk]
    assert order == ["pick frame", "insert frame stand", "pick tool", "hang tool frame"]


def test_blocking_yields_a_different_skeleton(domain):
    p = load_problem(PROBLEMS / "mug_picking.pddl", domain=domain)
    for planner in ("symk", "fast-downward"):
        gen = SkeletonGenerator(domain, p, planner=planner)
        first = gen.next()
        assert [str(a) for a in first] == ["pick mug"]
        gen.block(first[0])
        second = gen.next()
        assert [str(a) for a in second] == ["pick mug"] and second[0].symbols != first[0].symbols
        assert not second.contains(first[0])
        gen.block(second[0])
        with pytest.raises(NoSkeletonError, match=r"goal \(holding mug\).*blocked") as e:
            gen.next()
        assert e.value.unreachable == (("holding", "mug"),) and len(e.value.blocked) == 2
        assert gen.blocked == [first[0], second[0]]


def test_top_k_gives_several_best_first(domain):
    p = load_problem(PROBLEMS / "three_mugs.pddl", domain=domain)
    gen = SkeletonGenerator(domain, p, planner="symk", k=8)
    sks = list(gen)
    assert len(sks) == 6  # the three pick-place pairs in every order
    assert len({s.actions for s in sks}) == 6 and all(len(s) == 6 for s in sks)
    assert gen.stats["calls"] == 2  # the Fast Downward probe and one SymK call (fewer than k: every plan there is)
    with pytest.raises(NoSkeletonError, match="no further skeleton"):
        gen.next()


def test_first_skeleton_comes_before_the_top_k_search(domain):
    """Fast Downward's plan is handed out before SymK runs; the next request runs SymK, which skips it."""
    p = load_problem(PROBLEMS / "three_mugs.pddl", domain=domain)
    gen = SkeletonGenerator(domain, p)
    first = gen.next()
    assert gen.stats["calls"] == 1 and len(first) == 6  # the probe alone, as short as any plan
    rest = list(gen)
    assert gen.stats["calls"] == 2 and len(rest) == 5 and first.actions not in {s.actions for s in rest}
    eager = SkeletonGenerator(domain, p, lazy_top_k=False)
    assert eager.next() == first and eager.stats["calls"] == 2


def test_top_k_search_ends_when_asked_for_more_plans_than_there_are(domain, tch):
    """TableClearHard has two orders; asked for eight, SymK's bidirectional search ran into its time limit
    on about one run in three (its backward half of the loopless search does not end on this domain, and
    which half steps next follows the steps' times). The forward search ends every time, both orders given."""
    from nodtamp.planning.skeleton import SYMK_RUN_S, SYMK_SEARCH

    assert SYMK_SEARCH.startswith("symk_fw(")
    gen = SkeletonGenerator(domain, tch)
    for _ in range(3):
        t0 = time.perf_counter()
        plans, complete = gen._symk_plans(gen.up_problem(), 8)
        assert complete and time.perf_counter() - t0 < SYMK_RUN_S
        assert len({sk.actions for sk in plans}) == 2


def test_blocked_action_leaves_the_queue(domain):
    p = load_problem(PROBLEMS / "table_clear.pddl", domain=domain)
    gen = SkeletonGenerator(domain, p)
    first = gen.next()
    gen.block(first[-1])  # every skeleton needs this action: nothing is left
    with pytest.raises(NoSkeletonError, match=r"blocked actions: \(place-mug-bin"):
        gen.next()


def test_unreachable_goal_names_the_missing_predicate(domain):
    p = _variant(domain, "(on mug_0 bin) (in mug_1 bin)")
    with pytest.raises(NoSkeletonError) as e:
        SkeletonGenerator(domain, p)
    msg = str(e.value)
    print("\n" + msg)
    assert "goal (on mug_0 bin)" in msg and "no operator adds 'on' for (mug, bin)" in msg
    assert "hang-tool-frame (tool, frame)" in msg
    assert e.value.unreachable == (("on", "mug_0", "bin"),)
    assert isinstance(e.value, NodTampError)
    assert explain_unreachable(domain, p) == str(e.value).split("\n  blocked")[0]


def test_planner_exhaustion_is_an_error_not_a_hang(domain):
    # mug_0 starts in the bin; objects inside something are not picked again, so it never reaches the cabinet
    # (the delete relaxation cannot see that: the generator starts, the planner finds nothing).
    p = _variant(domain, "(in mug_0 cabinet)", init="(handempty) (in mug_0 bin)")
    gen = SkeletonGenerator(domain, p)
    with pytest.raises(NoSkeletonError, match="no further skeleton.*0 skeleton"):
        gen.next()
    assert list(SkeletonGenerator(domain, p)) == []


def test_bad_arguments(domain, tch):
    with pytest.raises(UnknownNameError, match="fast-downward"):
        SkeletonGenerator(domain, tch, planner="lama")
    gen = SkeletonGenerator(domain, tch, planner="fast-downward")
    with pytest.raises(UnknownNameError, match="pick-mug"):
        gen.block(GroundAction("pick-cup", "pick", ("cup",), ()))


def test_planner_runs_pin_the_hash_seed_and_restore_it(domain, tch, monkeypatch):
    import os

    from nodtamp.planning import skeleton as skeleton_mod

    monkeypatch.setenv("PYTHONHASHSEED", "123")
    seen = []
    real = skeleton_mod.SkeletonGenerator._oneshot

    def spy(self, problem, name):
        seen.append(os.environ.get("PYTHONHASHSEED"))
        return real(self, problem, name)

    monkeypatch.setattr(skeleton_mod.SkeletonGenerator, "_oneshot", spy)
    SkeletonGenerator(domain, tch, planner="fast-downward").next()
    assert seen == [skeleton_mod.PLANNER_HASH_SEED]
    assert os.environ["PYTHONHASHSEED"] == "123"


@pytest.mark.parametrize("planner", ["fast-downward", "symk"])
def test_planner_output_stays_out_of_the_working_directory(domain, tch, planner, tmp_path, monkeypatch):
    # The planners' driver writes ./output.sas by default, so two workers planning in one folder overwrote
    # each other's translation. A directory squatting on that name makes any use of ./output.sas fail.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "output.sas").mkdir()
    sk = SkeletonGenerator(domain, tch, planner=planner).next()
    assert [str(a) for a in sk.actions][:2] == ["pick mug_0", "insert mug_0 cabinet"]
    assert list(tmp_path.iterdir()) == [tmp_path / "output.sas"]


def test_widen_gives_another_order_of_the_same_actions(domain, tch):
    """A skeleton set aside without blocking any action (a neighbour was in the way of one): the one-shot
    planner has nothing new, the widened (top-k) search gives the same four actions in the other order."""
    gen = SkeletonGenerator(domain, tch, planner="fast-downward")
    first = gen.next()
    with pytest.raises(NoSkeletonError, match="no further skeleton"):
        gen.next()
    gen.widen()
    second = gen.next()
    assert set(second.actions) == set(first.actions) and second.actions != first.actions
    assert [str(a) for a in second][0] == "pick mug_1"


def test_widening_needs_no_second_solvability_probe(domain, tch, monkeypatch):
    """The one-shot plan on the same blocked facts already proves the task solvable: the widened SymK
    search starts without calling Fast Downward again; a block() changes the facts and probes anew."""
    from nodtamp.planning import skeleton as skeleton_mod

    calls = []
    real = skeleton_mod.SkeletonGenerator._oneshot

    def spy(self, problem, name):
        calls.append(name)
        return real(self, problem, name)

    monkeypatch.setattr(skeleton_mod.SkeletonGenerator, "_oneshot", spy)
    gen = SkeletonGenerator(domain, tch, planner="fast-downward")
    first = gen.next()
    gen.widen()
    second = gen.next()
    assert second.actions != first.actions and calls == ["fast-downward"]
    gen.block(second.actions[0])
    try:
        gen.next()
    except NoSkeletonError:
        pass
    assert calls == ["fast-downward", "fast-downward"]


def test_a_symk_run_stopped_at_its_limit_does_not_end_the_search(domain, tch, monkeypatch):
    """A SymK run that hits its time limit (under load it sometimes stalls after one plan) gives no proof that
    the plans it returned are all there are: the next request runs SymK again instead of giving up."""
    import nodtamp.planning.skeleton as skeleton

    monkeypatch.setattr(skeleton, "SYMK_RUN_S", 1e-3)  # every SymK run stops at once; the probe still answers
    gen = SkeletonGenerator(domain, tch, planner="symk", k=8, lazy_top_k=False)  # SymK on the first request
    first = gen.next()
    assert "stopped at its" in gen._note
    monkeypatch.setattr(skeleton, "SYMK_RUN_S", 20.0)
    second = gen.next()  # before the fix: NoSkeletonError, one order only
    assert second.actions != first.actions and set(second.actions) == set(first.actions)


def test_a_symk_run_that_stalls_after_the_given_plans_is_tried_once_more(domain, tch):
    """A run stopped at its limit with only plans already given (seen once in a clean-clone `make test`)
    is retried like an empty one, not taken as the end of the search."""
    gen = SkeletonGenerator(domain, tch, planner="symk", k=1)
    first = gen.next()
    real = gen._symk_plans
    calls = []

    def stalls_once(problem, asked):
        calls.append(asked)
        if len(calls) == 1:
            return [first], False  # what a stalled run returns: the first order again, incomplete
        return real(problem, asked)

    gen._symk_plans = stalls_once
    second = gen.next()
    assert second.actions != first.actions and set(second.actions) == set(first.actions)
    assert calls[:2] == [1, 1] and gen.stats["symk_retries"] == 1  # the retry, then k doubles as usual
