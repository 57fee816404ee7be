"""The names a skill's constraints and modes are written with (no imports: the planner's domain code
reads them without loading the descriptor field).

``GRIPPER`` stands for the hand in a constraint pair (``(mug, "gripper")``: the mug held). A skill's mode
is ``HAND_OBJECT`` (the hand acts on one object: a pick) or ``OBJECT_OBJECT`` (a held object is placed
relative to another: place, insert, hang).
"""

from __future__ import annotations

__all__ = ["GRIPPER", "HAND_OBJECT", "OBJECT_OBJECT"]

GRIPPER = "gripper"
HAND_OBJECT = "hand-object"
OBJECT_OBJECT = "object-object"
