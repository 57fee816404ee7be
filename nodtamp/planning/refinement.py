"""The records of a refinement (:mod:`nodtamp.planning.refine`): what it is asked to do
(:class:`RefineSettings`) and what it gives (:class:`Refinement`)."""

from __future__ import annotations

from dataclasses import dataclass

from nodtamp.plan import PlanStep
from nodtamp.planning.step_failure import StepFailure

__all__ = ["RefineSettings", "Refinement"]


@dataclass(frozen=True)
class RefineSettings:
    """approach_m: pre-pose distance before each skill segment; lift_m / retreat_m: after a pick / a
    release; motion_timeout_s: per motion query; joint_speed_rad_s: of planned transit/transfer;
    plan_motion: RRT-Connect with collision checks (else joint-space straight lines, unchecked);
    sweep_check: a step whose tracked set-points sweep the arm into another object fails (with
    ``plan_motion`` only); next_minimum_tries: a step the arm cannot carry out is adapted again from the
    next distinct minima of its key pose, up to this many times (``adapt`` is then called with ``rank=``;
    the ``next_minimum`` correction, 0 for the paper's method); turn_lookahead: a placement a later skill
    works on is turned about its symmetry axis where that brings the later skill into reach
    (:mod:`nodtamp.planning.turn_lookahead`; the ``turn_lookahead`` correction, off for the paper's
    method); sweep_reorders: a step whose set-points sweep the arm into an object a later step picks
    fails at once, its next minima untried (another order moves that object first; the solve tries them
    where every order sweeps)."""

    approach_m: float = 0.08
    lift_m: float = 0.12
    retreat_m: float = 0.10
    motion_timeout_s: float = 10.0
    joint_speed_rad_s: float = 0.8
    plan_motion: bool = True
    sweep_check: bool = True
    next_minimum_tries: int = 0
    turn_lookahead: bool = False
    sweep_reorders: bool = False


@dataclass(frozen=True, eq=False)
class Refinement:
    """The planned steps (all of them, or those before the ``failure``)."""

    steps: tuple[PlanStep, ...]
    failure: StepFailure | None = None
