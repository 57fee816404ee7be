"""The records of a solve: ``Status``, ``PlanStep``, ``Plan``, the ``Solution`` and the stage timer.

A plan is a list of backend steps per skeleton action:

* pick: motion (transit) to a pre-grasp ``approach_m`` back along the skill's own approach direction,
  a straight line onto the adapted trajectory's first pose, the adapted set-points, close, lift
  ``lift_m`` straight up;
* object-object (place / insert / hang): motion (transfer, the held object attached to the hand in the
  planning scene) to the pre-pose, straight line in, the adapted set-points, open, retreat ``retreat_m``
  back along the TCP approach axis (and up for a top-down release).

This module imports no simulator: ``Solution.execute`` runs the plan in the backend it was made in,
through the backend protocol -- open loop (``replan=0``: every command in one ``execute``), or closed
loop (``replan=N``: skill by skill, observing after each and replanning up to N times where a skill's
effect is not seen; the ``closed_loop`` that ``nodtamp.solve`` hands in, :mod:`nodtamp.planning.replanning`).
"""

from __future__ import annotations

import contextlib
import enum
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from nodtamp.errors import InvalidInputError, NodTampError

__all__ = ["Plan", "PlanStep", "Solution", "StageTimer", "Status"]


class Status(enum.Enum):
    SOLVED = "SOLVED"
    NOT_VISIBLE = "NOT_VISIBLE"
    NO_SKELETON = "NO_SKELETON"
    NO_BINDING = "NO_BINDING"
    ADAPTATION_FAILED = "ADAPTATION_FAILED"
    MOTION_FAILED = "MOTION_FAILED"
    TIMEOUT = "TIMEOUT"


STAGES = ("perception", "skeleton", "reasoning", "adaptation", "motion")
"""The planning stages ``Solution.timings`` always has (plus ``planning_total``)."""


class StageTimer:
    """Seconds spent per planning stage, summed over every call of :meth:`add`."""

    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, key: str, seconds: float) -> None:
        self.t[key] = self.t.get(key, 0.0) + seconds


@dataclass(frozen=True, eq=False)
class PlanStep:
    """One skeleton action as planned: the ``action`` string (``pick mug_0``), the chosen demo skill's
    ``label``, the adapted skill, its backend ``commands`` in order, and the motion-planning seconds."""

    action: str
    label: str
    adapted: Any
    commands: tuple[Any, ...]
    motion_s: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Plan:
    """The skeleton, the reasoner's binding (with its cost tables) and the planned steps."""

    skeleton: Any
    binding: Any
    steps: tuple[PlanStep, ...]

    @property
    def commands(self) -> list[Any]:
        return [c for s in self.steps for c in s.commands]


@dataclass(frozen=True, eq=False)
class Solution:
    """The result of :func:`nodtamp.solve.solve` (never None).

    Fields: status; plan (None unless SOLVED, or the partial plan of the last failure); timings
    (seconds per stage: perception, skeleton, reasoning, adaptation, motion, planning_total); messages
    (what happened, in order); method; seed; backend (the world the plan was made in, for ``execute``);
    closed_loop: ``(solution, replans) -> Outcome``, the closed-loop execution ``execute(replan=N)`` runs
    (``nodtamp.solve`` sets it: a ``nodtamp.planning.replanning.ClosedLoop``).
    """

    status: Status
    plan: Plan | None
    timings: Mapping[str, float]
    messages: tuple[str, ...]
    method: Any
    seed: int
    problem: Any = None
    backend: Any = None
    info: Mapping[str, Any] = field(default_factory=dict)
    closed_loop: Any = None

    @property
    def skeleton(self) -> list[str]:
        """The grounded actions of the (last tried) skeleton, e.g. ``["pick mug_0", "insert mug_0 cabinet"]``."""
        return [str(a) for a in self.plan.skeleton.actions] if self.plan is not None else []

    @property
    def chosen_demos(self) -> list[str]:
        """The demo skill chosen for each skeleton step by the reasoner (same order)."""
        return list(self.plan.binding.labels) if self.plan is not None and self.plan.binding is not None else []

    @property
    def corrections_used(self) -> list[dict[str, Any]]:
        """Per planned step, the adaptation corrections outside the paper that fired and were taken:
        ``{"action": "pick mug_0", "label": "mug_handle_pick", "corrections": {"grasp_check":
        {"fired": True, "taken": False}, ...}, "detail": {"grasp_check": {"field_mismatch_m": 0.004, ...}}}``
        (``AdaptedSkill.corrections_summary``, ``corrections_detail``)."""
        if self.plan is None:
            return []
        return [
            {"action": s.action, "label": s.label, "corrections": s.adapted.corrections_summary(),
             "detail": s.adapted.corrections_detail()}
            for s in self.plan.steps
        ]

    def execute(self, *, replan: int = 0, gif: str | os.PathLike[str] | None = None, gif_fps: float = 10.0) -> Any:
        """Run the plan in the backend it was made in and judge the goal; returns the backend's ``Outcome``.

        ``replan``: 0 runs every command open loop in one ``execute`` call; N > 0 runs skill by skill,
        observes after each and replans from the observed state where a skill's effect is not seen, up
        to N times in all (``Outcome.info["replans"]``: one record per replan, ``info["effect_checks"]``:
        one per executed skill). ``gif``: also write an animation of the execution there, by the
        backend's ``recording(path, fps)`` context (a backend without one cannot record)."""
        if self.status is not Status.SOLVED or self.plan is None:
            raise NodTampError(f"cannot execute a solution with status {self.status.value}: {self.messages[-1:]}")
        if self.backend is None:
            raise NodTampError("this solution has no backend to execute in (it was closed)")
        if isinstance(replan, bool) or not isinstance(replan, numbers.Integral) or replan < 0:
            raise InvalidInputError("replan", replan, "a number of replans >= 0 (0: open loop)")
        if replan > 0 and self.closed_loop is None:
            raise NodTampError(
                "this solution has no closed_loop to replan with (make it with nodtamp.solve.solve), "
                "or execute it open loop with replan=0"
            )
        recording: Any = contextlib.nullcontext()
        if gif is not None:
            if not hasattr(self.backend, "recording"):
                raise NodTampError(
                    f"cannot write {os.fspath(gif)!r}: the backend {type(self.backend).__name__} has no "
                    "recording(path, fps) to record an animation with"
                )
            recording = self.backend.recording(gif, gif_fps)
        with recording:
            if replan == 0:
                return self.backend.execute(self.plan.commands)
            return self.closed_loop(self, int(replan))

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()

    def to_dict(self, outcome: Any = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "status": self.status.value,
            "method": self.method.name,
            "seed": self.seed,
            "skeleton": self.skeleton,
            "chosen_demos": self.chosen_demos,
            "timings": {k: round(float(v), 4) for k, v in self.timings.items()},
            "messages": list(self.messages),
            "corrections_used": self.corrections_used,
        }
        if self.plan is not None and self.plan.binding is not None:
            d["binding_cost"] = float(self.plan.binding.cost)
            d["cost_tables"] = [t.to_dict() for t in self.plan.binding.tables]
        if outcome is not None:
            d["success"] = bool(outcome.success)
            d["outcome_messages"] = list(outcome.messages)
            info = getattr(outcome, "info", None) or {}
            d["replans"] = list(info.get("replans", []))
            if "effect_checks" in info:
                d["effect_checks"] = list(info["effect_checks"])
            if "goal" in info:
                d["goal_details"] = dict(info["goal"])
            execution = self.execution_record(info, getattr(outcome, "steps", ()))
            if execution:
                d["execution"] = execution
        return d

    def execution_record(self, info: Mapping[str, Any], reports: Any = ()) -> list[dict[str, Any]]:
        """Per planned skill of an open-loop run, what the ground truth did (reporting only): ``{"action",
        "completed", "held_after", "moved_mm": {object: distance moved during the skill, mm, for those
        that moved more than 1 mm}, "tilt_after_deg": {each of those: its z axis from the vertical after
        the skill}, "max_tracking_mm": the largest TCP tracking error of its commands (an arm blocked by a
        contact falls centimetres behind)}``, from a simulated backend's ``info["step_states"]`` (one state
        before the first command and one after each executed command) and the step ``reports`` (one per
        executed command); [] when there are none or the run replanned."""
        states = info.get("step_states")
        if not states or info.get("replans") or self.plan is None:
            return []
        out, start, reports = [], 0, list(reports)
        for step in self.plan.steps:
            end = start + len(step.commands)
            a, b = states[min(start, len(states) - 1)], states[min(end, len(states) - 1)]
            moved = {}
            for name, p in b["positions"].items():
                q = a["positions"].get(name, p)
                mm = 1000.0 * sum((x - y) ** 2 for x, y in zip(p, q, strict=True)) ** 0.5
                if mm > 1.0:
                    moved[name] = round(mm, 1)
            tilt = b.get("tilt_deg", {})
            errors = [float(r.max_position_error_m) for r in reports[start:end]]
            out.append({"action": step.action, "completed": end < len(states), "held_after": b["held"],
                        "moved_mm": moved, "tilt_after_deg": {n: tilt[n] for n in moved if n in tilt},
                        "max_tracking_mm": round(1000.0 * max(errors), 1) if errors else None})
            start = end
        return out
