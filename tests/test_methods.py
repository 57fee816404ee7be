"""Methods: names, modes as string enums, the paper's method without corrections."""

from __future__ import annotations

from pathlib import Path

import pytest

from nodtamp.errors import UnknownNameError
from nodtamp.methods import METHODS, Adaptation, Method, Motion, Reasoning, get_method
from nodtamp.solve import solve

PROBLEMS = Path("problems")


def test_methods_are_named():
    assert set(METHODS) == {"ours", "ours-paper", "o-sr", "o-mp", "nsc", "ndf+", "mimicgen+"}
    # The baselines as the paper defines them: NDF+ is the field's key pose without ours' corrections.
    assert not METHODS["ndf+"].corrections and not METHODS["ours-paper"].corrections
    with pytest.raises(UnknownNameError, match="valid choices"):
        solve(PROBLEMS / "mug_picking.pddl", method="oracle")
    with pytest.raises(UnknownNameError, match="ucs"):
        Method("x", reasoning="greedy")


def test_modes_parse_from_strings_and_stay_strings():
    m = Method("x", reasoning="random", motion="linear", adaptation="key_pose")
    assert (m.reasoning, m.motion, m.adaptation) == (Reasoning.RANDOM, Motion.LINEAR, Adaptation.KEY_POSE)
    assert m == Method("x", reasoning=Reasoning.RANDOM, motion=Motion.LINEAR, adaptation=Adaptation.KEY_POSE)
    assert m.motion == "linear" and str(m.adaptation) == "key_pose" and f"{m.reasoning}" == "random"
    assert {"key_pose": 1}[m.adaptation] == 1  # hashed as its value
    with pytest.raises(UnknownNameError, match="trajectory"):
        Method("x", adaptation="dance")


def test_ours_paper_is_ours_without_corrections():
    ours, paper = METHODS["ours"], METHODS["ours-paper"]
    assert ours.corrections and not paper.corrections
    assert (paper.reasoning, paper.motion, paper.adaptation) == (ours.reasoning, ours.motion, ours.adaptation)
    assert all(m.corrections for name, m in METHODS.items() if name not in ("ours-paper", "ndf+"))


def test_get_method():
    assert get_method("o-mp") is METHODS["o-mp"]
    custom = Method("mine", motion="linear")
    assert get_method(custom) is custom
    with pytest.raises(UnknownNameError, match="ours-paper"):
        get_method("paper")


def test_a_method_without_corrections_takes_some_back_by_name():
    m = get_method("ours-paper+next_minimum+upright_prior")
    assert m.name == "ours-paper+next_minimum+upright_prior" and not m.corrections
    assert m.with_corrections == ("next_minimum", "upright_prior")
    assert get_method("ndf++next_minimum").adaptation == "key_pose"
    with pytest.raises(UnknownNameError, match="next_minimum"):
        get_method("ours-paper+next_min")
    with pytest.raises(UnknownNameError, match="ours-paper"):  # ours has every correction already
        get_method("ours+next_minimum")


def test_the_added_corrections_are_the_only_ones_on():
    from nodtamp.skills import Correction
    from nodtamp.solve import SolveSettings, _adapt_settings, _refine_settings

    for name, on in (("ours-paper", set()), ("ours-paper+next_minimum", {"next_minimum"})):
        method = get_method(name)
        adapt = _adapt_settings(method, SolveSettings(), 0)
        assert {c.value for c in Correction if adapt.corrections.enabled(c)} == on
        tries = _refine_settings(method, SolveSettings(), adapt).next_minimum_tries
        assert tries == (adapt.corrections.next_minimum_tries if on else 0)
    ours = _adapt_settings(METHODS["ours"], SolveSettings(), 0)
    assert _refine_settings(METHODS["ours"], SolveSettings(), ours).next_minimum_tries == 3
