"""Moving a plan's set-points to where the cameras see an object, instead of where the plan believes it.

A plan is adapted open loop to its belief: a picked object rides in the hand from the grasp it planned,
a released one stays where the plan let it go. In closed-loop execution
(:mod:`nodtamp.planning.replanning`) two corrections check that belief before a tight placement (the
demo's objects touching over many points: a peg in its hole, a ring on a hook) and move the
placement's TCP set-points where the object is seen elsewhere:

* :func:`in_hand_correction` (``in_hand_registration``): after a pick, the object's cloud seen before the
  pick, carried by the hand, registered onto the one seen in the hand
  (:func:`~nodtamp.perception.in_hand.register_in_hand`); the placement after it is moved in the TCP
  frame so that the object, where it sits, follows the planned path.
* :func:`placed_target_fit` (``placed_target_registration``): before a placement onto an object the run
  set down earlier, the target's cloud as the plan believed it (``PlanStep.info["target_cloud"]``,
  moved by ``["target_motion"]`` since it was seen) registered onto the one seen now, on the parts both
  views hold (:func:`~nodtamp.perception.belief_fit.register_belief`); the placement is moved with it in
  the world frame (or, in the closed loop, adapted again to the target as seen).

Poses are (4, 4); ``corrections`` is the :class:`~nodtamp.skills.corrections.Corrections` whose
tolerances apply (None: the check is off).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand
from nodtamp.errors import UnknownNameError
from nodtamp.perception.belief_fit import register_belief
from nodtamp.perception.in_hand import register_in_hand
from nodtamp.skills.modes import HAND_OBJECT
from nodtamp.skills.placement_correction import tight_placement

__all__ = ["grasp_set_point", "in_hand_correction", "placed_target_fit", "retargeted"]

ModeOf = Callable[[Any], str]
"""A skeleton action -> its operator's mode (``hand-object`` or ``object-object``)."""


def retargeted(plan: Any, i: int, D: np.ndarray, side: str = "hand") -> Any:
    """``plan`` with step ``i``'s TCP set-points ``T_world_ee`` right-multiplied by ``D`` (4, 4; ``side=
    "hand"``): an object held at ``inv(D) @ T_ee_obj`` instead of the planned ``T_ee_obj`` then follows the
    planned path; or left-multiplied (``side="world"``): the whole placement moved with a target that
    stands at ``D @ T_world_target`` instead of the planned ``T_world_target``. The joint path to the step's
    pre-pose stays; the controller's IK takes up the few millimetres from there."""
    if side not in ("hand", "world"):
        raise UnknownNameError("side of a retargeting", side, ("hand", "world"))
    step = plan.steps[i]

    def moved(T: np.ndarray) -> np.ndarray:
        return T @ D if side == "hand" else D @ T

    commands = tuple(
        EESetpoints(moved(np.asarray(c.T_world_ee, dtype=float))) if isinstance(c, EESetpoints) else c
        for c in step.commands
    )
    steps = (*plan.steps[:i], dataclasses.replace(step, commands=commands), *plan.steps[i + 1:])
    return dataclasses.replace(plan, steps=steps)


def grasp_set_point(step: Any) -> np.ndarray:
    """(4, 4) the TCP pose a pick step closes the fingers at: its last set-point before the close (the
    adapted grasp, or the grasp turned half a turn where the refinement took that variant)."""
    last = None
    for c in step.commands:
        if isinstance(c, GripperCommand):
            break
        if isinstance(c, EESetpoints):
            last = c
    if last is None:  # pragma: no cover - every planned pick has set-points before its close
        return np.asarray(step.adapted.T_world_ee, dtype=float)[-1]
    return np.asarray(last.T_world_ee, dtype=float)[-1]



def in_hand_correction(
    corrections: Any, plan: Any, i: int, mode_of: ModeOf, before: Mapping[str, Any], clouds: Mapping[str, Any],
    obs: Any,
) -> tuple[dict[str, Any] | None, np.ndarray | None]:
    """After the pick ``plan.steps[i]`` whose effect was seen, where the next step sets the object down in a
    tight placement: the fit (``InHandFit.to_dict`` with ``retargeted``; None where nothing was checked) and
    the TCP-frame correction ``D`` (4, 4) of that step's set-points when the object sits farther than
    ``in_hand_tolerance_m`` from where the plan holds it (else None). ``before`` / ``clouds``: the clouds
    seen before the pick and now; ``obs``: the observation now."""
    c = corrections
    action = plan.skeleton.actions[i]
    if c is None or mode_of(action) != HAND_OBJECT or i + 1 >= len(plan.steps):
        return None, None
    name = action.objects[0]
    nxt = plan.binding.candidates[i + 1]
    if before.get(name) is None or clouds.get(name) is None or not tight_placement(nxt.skill, c):
        return None, None
    if nxt.bindings.get(nxt.skill.params[0]) != name:
        return None, None  # the next step does not carry this object
    fit, _ = register_in_hand(before[name], grasp_set_point(plan.steps[i]), obs.T_world_ee, clouds[name])
    off = fit.believed and fit.shift_max_m > float(c.in_hand_tolerance_m)
    record = {**fit.to_dict(), "retargeted": bool(off)}
    if not off:
        return record, None
    T_world_ee = np.asarray(obs.T_world_ee, dtype=float)
    return record, np.linalg.inv(T_world_ee) @ np.linalg.inv(fit.T_correction) @ T_world_ee


def placed_target_fit(
    corrections: Any, plan: Any, i: int, mode_of: ModeOf, placed: Collection[str], clouds: Mapping[str, Any],
    obs: Any,
) -> dict[str, Any] | None:
    """Before the tight placement ``plan.steps[i]`` onto an object in ``placed`` (set down earlier by the
    run) that is seen now (``clouds``, ``obs``): the fit of its believed cloud onto the seen one
    (``BeliefFit.to_dict`` with the ``target`` and ``retargeted``, plus ``T_correction`` (4, 4, world)
    where the target sits farther than ``placed_target_tolerance_m`` from its belief), else None."""
    c = corrections
    action = plan.skeleton.actions[i]
    if c is None or mode_of(action) == HAND_OBJECT:
        return None
    step, cand = plan.steps[i], plan.binding.candidates[i]
    target, believed = step.info.get("target"), step.info.get("target_cloud")
    if target not in placed or believed is None or clouds.get(target) is None:
        return None
    if not tight_placement(cand.skill, c):
        return None
    cameras = np.array([f.T_world_camera[:3, 3] for f in obs.frames], dtype=float)
    fit, _ = register_belief(believed, clouds[target], f"believed cloud of {target}",
                             T_then_now=step.info.get("target_motion"), cameras=cameras)
    off = fit.believed and fit.shift_max_m > float(c.placed_target_tolerance_m)
    out: dict[str, Any] = {"target": target, **fit.to_dict(), "retargeted": bool(off)}
    if off:
        out["T_correction"] = fit.T_correction
    return out
