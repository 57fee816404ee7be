"""Reasoner: uniform-cost search over demo bindings (real library, shipped weights)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nodtamp.planning.reasoner import goal_references, random_binding, solve_binding
from nodtamp.planning.streams import StepStream


@pytest.fixture(scope="module")
def streams():
    """TableClearHard's type-level skeleton with every mug skill as a candidate of each step."""
    from nodtamp.skills import SkillLibrary

    s = {k.label: k for k in SkillLibrary.from_domain("domains/tabletop")}
    picks = [s["mug_handle_pick"], s["mug_rim_pick"]]
    places = [s["mug_cabinet_insert"], s["mug_bin_place"]]
    return [
        StepStream(picks, ["mug_0"]),
        StepStream(places, ["mug_0", "cabinet"]),
        StepStream(picks, ["mug_1"]),
        StepStream(places, ["mug_1", "bin"]),
    ]


def _brute_force(streams):
    best = None
    for choice in itertools.product(*(range(len(s.skills)) for s in streams)):
        state, cost = {}, 0.0
        for s, i in zip(streams, choice, strict=True):
            cand = next(c for c in s.candidates(state) if c.skill is s.skills[i])
            cost += cand.cost
            state = s.apply(cand, state)
        if best is None or cost < best[0] - 1e-12:
            best = (cost, tuple(s.skills[i].label for s, i in zip(streams, choice, strict=True)))
    return best


def test_ucs_finds_the_cheapest_binding(streams):
    b = solve_binding(streams)
    cost, labels = _brute_force(streams)
    assert b.cost == pytest.approx(cost)
    assert b.labels == labels
    # Each object-object step uses the demo whose grasp matches the chosen pick.
    pairs = {b.labels[0]: b.labels[1], b.labels[2]: b.labels[3]}
    assert pairs == {"mug_handle_pick": "mug_cabinet_insert"} or all(
        (p, q) in {("mug_handle_pick", "mug_cabinet_insert"), ("mug_rim_pick", "mug_bin_place")}
        for p, q in pairs.items()
    )


def test_cost_tables_cover_related_steps(streams):
    b = solve_binding(streams)
    steps = {(t.step_from, t.step_to) for t in b.tables}
    assert steps == {(0, 1), (2, 3)}
    t = next(t for t in b.tables if (t.step_from, t.step_to) == (0, 1))
    assert t.costs.shape == (2, 2)
    # Matching grasps are the diagonal of (handle, rim) x (insert, place): cheaper than the swaps.
    assert t.costs[0, 0] < t.costs[0, 1] and t.costs[1, 1] < t.costs[1, 0]
    assert t.to_dict()["rows"] == ["mug_handle_pick", "mug_rim_pick"]


def test_goal_term_can_decide(streams):
    """A goal reference equal to the bin place's effect makes the search end on that demo."""
    lib_place = streams[3].skills[1]
    refs = {("mug_1", "bin"): [lib_place.eff[0]]}
    b = solve_binding(streams, refs)
    assert b.labels[3] == "mug_bin_place"
    assert b.goal_cost == pytest.approx(0.0, abs=1e-6)


def test_random_binding_is_seeded(streams):
    a = random_binding(streams, np.random.default_rng(3))
    b = random_binding(streams, np.random.default_rng(3))
    assert a.labels == b.labels
    seen = {random_binding(streams, np.random.default_rng(s)).labels for s in range(12)}
    assert len(seen) > 1


def test_goal_references_are_the_demo_effects_of_the_goal_categories():
    """Each goal relation gets the effects of the demos relating objects of the same categories."""
    from types import SimpleNamespace

    from nodtamp.skills import SkillLibrary

    library = list(SkillLibrary.from_domain("domains/tabletop"))
    problem = SimpleNamespace(
        objects={"mug_0": "mug", "mug_1": "mug", "cabinet": "cabinet", "bin": "bin"},
        scene_goal=(("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"), ("clear", "table")),
    )
    refs = goal_references(problem, library)
    assert set(refs) == {("mug_0", "cabinet"), ("mug_1", "bin")}
    by_label = {s.label: s for s in library}
    assert [id(c) for c in refs[("mug_0", "cabinet")]] == [id(c) for c in by_label["mug_cabinet_insert"].eff]
    assert [id(c) for c in refs[("mug_1", "bin")]] == [id(c) for c in by_label["mug_bin_place"].eff]
