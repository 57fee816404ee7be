"""The in-hand benchmark: a real pick in PyBullet, its figures against the simulator's truth."""

from __future__ import annotations

from nodtamp.bench.in_hand import measure_in_hand


def test_a_mug_pick_is_measured_against_the_truth():
    r = measure_in_hand("problems/mug_picking.pddl", "mug", 2)
    assert r["status"] == "SOLVED", r
    assert set(r) == {"seed", "status", "before_max_mm", "after_max_mm", "gain", "believed", "fit_shift_max_mm"}
    # A mug held by its handle moves little in the hand; the believed fit lands within a couple of mm.
    assert 0.0 <= r["before_max_mm"] < 20.0 and r["after_max_mm"] < 20.0
    assert not r["believed"] or r["after_max_mm"] < 3.0, r
