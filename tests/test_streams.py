"""Streams: candidates of a step ordered by constraint-feature distance (real library, shipped weights)."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.planning.streams import StepStream, bind_skill, scene_pair, step_skills


@pytest.fixture(scope="module")
def library():
    from nodtamp.skills import SkillLibrary

    return SkillLibrary.from_domain("domains/tabletop")


def _by_label(library):
    return {s.label: s for s in library}


def test_pick_stream_without_state_keeps_library_order(library):
    s = _by_label(library)
    stream = StepStream([s["mug_handle_pick"], s["mug_rim_pick"]], ["mug_0"])
    got = list(stream.candidates({}))
    assert [c.label for c in got] == ["mug_handle_pick", "mug_rim_pick"]
    assert all(c.cost == 0.0 for c in got)
    assert got[0].bindings == {"mug": "mug_0"}


@pytest.mark.parametrize(
    ("pick", "best"), [("mug_handle_pick", "mug_cabinet_insert"), ("mug_rim_pick", "mug_bin_place")]
)
def test_object_object_candidates_follow_the_grasp(library, pick, best):
    """After a pick, the place/insert whose demo used the same grasp comes first (feature distance)."""
    s = _by_label(library)
    picks = StepStream([s[pick]], ["mug_0"])
    (c,) = list(picks.candidates({}))
    state = picks.apply(c, {})
    assert ("gripper", "mug_0") in state
    # Both object-object mug skills, asked as if they went to the same target.
    stream = StepStream([s["mug_cabinet_insert"], s["mug_bin_place"]], ["mug_0", "recept"])
    order = list(stream.candidates(state))
    assert order[0].label == best
    assert order[0].cost < order[1].cost
    # The index order agrees with brute-force scoring.
    assert [o.cost for o in order] == sorted(stream.cost(i, state) for i in range(2))
    after = stream.apply(order[0], state)
    assert ("gripper", "mug_0") not in after and ("mug_0", "recept") in after


def test_bad_inputs(library):
    s = _by_label(library)
    with pytest.raises(InvalidInputError, match="candidate skills"):
        StepStream([], ["mug_0"])
    with pytest.raises(InvalidInputError, match="1 objects"):
        bind_skill(s["mug_rim_pick"], ["a", "b"])
    assert scene_pair(("gripper", "mug"), {"mug": "mug_3"}) == ("gripper", "mug_3")
    assert np.isfinite(StepStream([s["mug_bin_place"]], ["m", "b"]).cost(0, {}))


def test_step_skills_are_the_domains_candidates_of_the_grasp_symbol(library):
    """The library skills of a grounded action, in the operator's order: those of its grasp symbol (the
    last symbol parameter) with symbols, else every demo of the operator."""
    from nodtamp.planning.domain import load_domain
    from nodtamp.planning.skeleton import GroundAction

    domain = load_domain("domains/tabletop")
    handle = domain.symbol_of("mug_handle_pick", "eff")
    rim = domain.symbol_of("mug_rim_pick", "eff")

    def labels(action, use_symbols=True):
        return [s.label for s in step_skills(domain, library, action, use_symbols)]

    assert labels(GroundAction("pick-mug", "pick", ("mug_0",), (handle,))) == ["mug_handle_pick"]
    assert labels(GroundAction("pick-mug", "pick", ("mug_0",), (handle,)), False) == ["mug_handle_pick", "mug_rim_pick"]
    assert labels(GroundAction("insert-mug-cabinet", "insert", ("mug_0", "cabinet"), (handle,))) == [
        "mug_cabinet_insert"
    ]
    assert labels(GroundAction("insert-mug-cabinet", "insert", ("mug_0", "cabinet"), (rim,))) == []
    # Several symbols: only the last (the grasp) counts, as solve always bound them.
    assert labels(GroundAction("pick-mug", "pick", ("mug_0",), (handle, rim))) == ["mug_rim_pick"]
    # A skill missing from the library is left out.
    assert step_skills(domain, [], GroundAction("pick-mug", "pick", ("mug_0",), (handle,)), True) == []
