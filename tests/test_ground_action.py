"""Skeleton records (nodtamp.planning.ground_action)."""

from __future__ import annotations

from nodtamp.planning.ground_action import GroundAction, Skeleton
from nodtamp.planning.skeleton import GroundAction as ReExported


def test_ground_action_string_form():
    a = GroundAction("insert-mug-cabinet", "insert", ("mug_0", "cabinet"), ("g_mug_0",))
    assert str(a) == "insert mug_0 cabinet"
    assert a.pddl == "(insert-mug-cabinet mug_0 cabinet g_mug_0)"
    assert a.blocked_atom == ("blocked-insert-mug-cabinet", "mug_0", "cabinet", "g_mug_0")
    sk = Skeleton((GroundAction("pick-mug", "pick", ("mug_0",), ("g_mug_0",)), a))
    assert str(sk) == "pick mug_0\ninsert mug_0 cabinet"
    assert len(sk) == 2 and sk[1] is a and list(sk) == [sk[0], a]
    assert sk.contains(a) and not sk.contains(GroundAction("pick-mug", "pick", ("mug_1",), ("g_mug_0",)))


def test_skeleton_module_still_exports_the_records():
    assert ReExported is GroundAction
