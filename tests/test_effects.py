"""Perceived skill effects on synthetic clouds: held after a pick, in / on a target after a release."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.perception import PointCloud
from nodtamp.perception.effects import RelationKind, check_held, check_relation, floor_height, relation_kind

RNG = np.random.default_rng(0)


def cylinder(center, radius, height, n=600):
    """Points on a vertical cylinder's side wall standing at ``center`` (x, y, z of its base), metres."""
    a = RNG.uniform(0, 2 * np.pi, n)
    z = RNG.uniform(0, height, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), center[2] + z], 1)


def box_walls(lo, hi, n=1500):
    """Points on the four side walls and the floor of an open box from ``lo`` to ``hi`` (a bin)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    p = RNG.uniform(lo, hi, (n, 3))
    face = RNG.integers(0, 5, n)
    p[face == 0, 0] = lo[0]
    p[face == 1, 0] = hi[0]
    p[face == 2, 1] = lo[1]
    p[face == 3, 1] = hi[1]
    p[face == 4, 2] = lo[2]
    return p


def tcp_at(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


MUG_ON_TABLE = cylinder((0.5, 0.0, 0.0), 0.04, 0.09)
MUG_LIFTED = MUG_ON_TABLE + [0.0, 0.0, 0.12]
BIN = box_walls((0.4, 0.2, 0.0), (0.6, 0.4, 0.08))


def test_held_after_a_lift_and_not_after_a_missed_grasp():
    tcp = tcp_at(0.5, 0.04, 0.12 + 0.07)  # at the rim of the lifted mug
    ok = check_held("mug", PointCloud("mug", "mug", MUG_LIFTED), tcp, 0.016, cloud_before=MUG_ON_TABLE, lift_m=0.12)
    assert ok.seen and ok.effect == "holding mug" and ok.reason == ""
    assert ok.evidence["rise_m"] == pytest.approx(0.12, abs=0.005) and ok.evidence["tcp_distance_m"] < 0.01
    # The fingers never closed: the hand lifted, the mug stayed on the table.
    missed = check_held("mug", MUG_ON_TABLE, tcp, 0.08, cloud_before=MUG_ON_TABLE, lift_m=0.12)
    assert not missed.seen and "from the TCP" in missed.reason and "rose 0.0 cm" in missed.reason
    # Closed on nothing, right beside the mug.
    empty = check_held("mug", MUG_ON_TABLE, tcp_at(0.5, 0.045, 0.07), 0.0)
    assert not empty.seen and "closed on nothing" in empty.reason
    assert not check_held("mug", None, tcp, 0.02).seen


def test_held_mug_that_slid_down_in_the_fingers_did_not_rise_with_the_lift():
    slid = MUG_ON_TABLE + [0.0, 0.0, 0.03]
    tcp = tcp_at(0.5, 0.04, 0.095)
    c = check_held("mug", slid, tcp, 0.02, cloud_before=MUG_ON_TABLE, lift_m=0.12)
    assert not c.seen and "rose 3.0 cm" in c.reason
    assert check_held("mug", slid, tcp, 0.02).seen  # at the fingers: without the lift, held


def test_in_bin_needs_the_base_inside_and_the_hand_away():
    inside = cylinder((0.5, 0.3, 0.005), 0.04, 0.09)
    away = tcp_at(0.5, 0.3, 0.35)
    c = check_relation("in", "mug", "bin", {"mug": inside, "bin": BIN}, away)
    assert c.seen, c.reason
    assert c.evidence["kind"] == "inside" and c.evidence["base_z"] == pytest.approx(0.005, abs=1e-3)
    beside = cylinder((0.5, 0.5, 0.0), 0.04, 0.09)  # landed beside the bin, 10 cm past its wall
    c = check_relation("in", "mug", "bin", {"mug": beside, "bin": BIN}, away)
    assert not c.seen and "outside the footprint of bin" in c.reason
    on_top = cylinder((0.5, 0.3, 0.14), 0.04, 0.09)  # resting high above the rim
    high = check_relation("in", "mug", "bin", {"mug": on_top, "bin": BIN}, away)
    assert not high.seen and "between the bottom and the top" in high.reason
    still_held = check_relation("in", "mug", "bin", {"mug": inside, "bin": BIN}, tcp_at(0.5, 0.34, 0.08))
    assert not still_held.seen and "still at the hand" in still_held.reason
    assert "bin not visible" in check_relation("in", "mug", "bin", {"mug": inside}, away).reason
    hidden = check_relation("in", "mug", "bin", {"bin": BIN}, away)  # let go, hidden by its target
    assert hidden.seen and hidden.evidence["unverified"] and "not visible" in hidden.reason


def test_on_needs_contact_and_off_the_table():
    post = cylinder((0.5, 0.0, 0.0), 0.01, 0.3)  # a stand's post
    hook = post[post[:, 2] > 0.25]
    ring = cylinder((0.5, 0.0, 0.22), 0.012, 0.05)  # a tool's ring hung round the post's top
    clouds = {"tool": ring, "frame": post, "hook": hook}
    c = check_relation("on", "tool", "frame", clouds, tcp_at(0.3, 0.0, 0.5))
    assert c.seen and c.evidence["kind"] == "supported", c.reason
    fallen = cylinder((0.5, 0.015, 0.0), 0.005, 0.05)  # fell, leaning on the post's foot
    c = check_relation("on", "tool", "frame", {"tool": fallen, "frame": post}, tcp_at(0.3, 0.0, 0.5))
    assert not c.seen and "lies on the table" in c.reason
    far = cylinder((0.8, 0.0, 0.2), 0.01, 0.05)
    c = check_relation("stacked", "tool", "frame", {"tool": far, "frame": post}, tcp_at(0.3, 0.0, 0.5), floor_z=0.0)
    assert not c.seen and "from frame" in c.reason


def test_stacked_seen_for_a_bowl_nested_low_in_another():
    """A bowl nested in a bowl sits one wall (a few mm) above the table: it is supported by its target,
    not lying on the table, because its base is over the target's footprint and above its bottom."""
    lower = cylinder((0.5, 0.2, 0.0), 0.08, 0.06)
    upper = cylinder((0.5, 0.2, 0.006), 0.07, 0.05)
    c = check_relation("stacked", "bowl_0", "bowl_1", {"bowl_0": upper, "bowl_1": lower}, tcp_at(0.5, 0.2, 0.3))
    assert c.seen and c.evidence["nested_in_target"], c.reason
    beside = cylinder((0.5, 0.2 + 0.16, 0.006), 0.06, 0.05)  # on the table next to it, touching
    c = check_relation("stacked", "bowl_0", "bowl_1", {"bowl_0": beside, "bowl_1": lower}, tcp_at(0.5, 0.2, 0.3))
    assert not c.seen and "lies on the table" in c.reason


def test_relation_kinds_and_floor():
    assert relation_kind("in") is RelationKind.INSIDE
    assert relation_kind("on") is relation_kind("stacked") is RelationKind.SUPPORTED
    assert floor_height({"mug": MUG_LIFTED, "bin": BIN}) == pytest.approx(0.0)
    with pytest.raises(InvalidInputError, match="clouds"):
        floor_height({})
    with pytest.raises(InvalidInputError, match="T_world_ee"):
        check_held("mug", MUG_ON_TABLE, np.eye(3), 0.02)
    with pytest.raises(InvalidInputError, match="cloud of mug"):
        check_relation("in", "mug", "bin", {"mug": np.zeros((0, 3)), "bin": BIN}, np.eye(4))
