"""``nodtamp bench sim``: its IK, perception and physics pieces (the replays run in ``nodtamp bench sim``)."""

from __future__ import annotations

from nodtamp.bench.sim import _ik_errors, _perception_chamfer_mm, _physics_step_s


def test_ik_errors_are_small_on_reachable_poses():
    mm, deg, seconds = _ik_errors(n=3)
    assert 0.0 <= mm < 1.0 and 0.0 <= deg < 1.0 and seconds > 0.0


def test_perception_and_physics_pieces_measure():
    # Fused noise-free clouds of the demo mug lie within a few millimetres of its surface.
    assert 0.0 < _perception_chamfer_mm(n_mugs=1) < 5.0
    assert _physics_step_s(n=10) > 0.0
