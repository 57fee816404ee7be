"""Closed-loop execution: run a plan skill by skill, observe after each, replan when its effect is not seen.

After every skill's commands the backend is observed (``observe()``: RGB-D -> segmented clouds, the TCP
pose, the gripper width) and the skill's effect is checked from that alone
(:mod:`nodtamp.perception.effects`): after a pick the object is in the gripper; after an object-object
skill it left the hand and lies in / on its target. When the effect is not seen and replans are left,
the observed state becomes a new :class:`~nodtamp.planning.problem.Problem` (``dataclasses.replace`` of
the solved one):

* init: the solved problem's init with the effects seen so far (a relation seen earlier and no longer
  seen is dropped), and the observed hand -- ``(holding obj g)`` when the object is still at the fingers
  (the grasp symbol of the pick that took it), else ``(handempty)``;
* goal: the goal atoms that do not hold in that init.

With ``in_hand`` set (the ``in_hand_registration`` correction), a pick whose effect is seen and whose
object the next step sets down in a tight placement (the two touching over many demo points: a peg in
its hole, a ring on a hook) is also checked for where the object sits in the hand
(:func:`~nodtamp.perception.in_hand.register_in_hand`: the cloud seen before the pick, carried by the
hand, registered onto the cloud seen now). Where it sits farther than the tolerance from where the plan
holds it, the placement's TCP set-points are moved so that the object, where it is in the hand, follows
the path the plan gave it (:func:`retargeted`): the rest of the plan stands, and no replan is spent.
With ``placed_target`` set (the ``placed_target_registration`` correction), a tight placement onto an
object this run set down earlier is checked the same way before it runs: the target's cloud as the plan
believed it (``PlanStep.info["target_cloud"]``) registered onto the one seen now
(:mod:`nodtamp.planning.retarget`). Where it sits farther than the tolerance, the rest of the plan is
adapted again to the target as seen -- a replan from the observed state with the held object's cloud as
the plan carries it (the fingers hide part of it in the hand), once per target, not counted against the
replans -- and where that finds no plan, the placement's set-points move with the target
(``retargeted(..., side="world")``).

It is planned by the ``replan`` callable (``nodtamp.solve`` passes ``solve`` with the same method,
settings, library and backend) and its plan runs from its first skill; a plan starting with an empty
hand whose fingers are closed first opens them. The backend's ground truth only judges the end: every
skill but a plan's last runs with ``check_goal=False`` where the backend's ``execute`` takes it, and the
returned ``Outcome`` is the last judged one, with every step report, and ``info["replans"]`` (one
:class:`ReplanRecord` dict per replan) and ``info["effect_checks"]`` (one per executed skill).
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nodtamp.backend import GripperCommand, Outcome
from nodtamp.perception import ObjectNotVisibleError, segment_point_clouds
from nodtamp.perception.effects import EffectCheck, check_held, check_relation, floor_height
from nodtamp.planning.domain import HAND_EMPTY, HOLDING
from nodtamp.planning.retarget import grasp_set_point, in_hand_correction, placed_target_fit, retargeted
from nodtamp.skills.modes import HAND_OBJECT

__all__ = ["ClosedLoop", "ReplanRecord", "goal_holds", "observed_problem", "retargeted"]

OPEN_WIDTH_M = 0.07  # fingers opened at least this far need no opening before a pick (fully open: 0.08 m)

Replan = Callable[..., Any]
"""(observed problem, the last seen cloud of every object[, believed clouds: name -> cloud taken instead of
the one seen]) -> a ``Solution`` planned in the same backend."""


@dataclass(frozen=True)
class ReplanRecord:
    """One replan: the executed skill ``step`` (0-based over the whole run) whose effect was not seen
    (``action``, its demo ``label``), the effect ``check`` and its evidence, the observed ``hand``
    (``empty`` / ``holding mug_0``), the replanned ``init`` and ``goal`` (PDDL atoms), and the replan's
    ``status``, ``skeleton`` and planning seconds."""

    step: int
    action: str
    label: str
    check: EffectCheck
    hand: str
    init: tuple[str, ...]
    goal: tuple[str, ...]
    status: str
    skeleton: tuple[str, ...]
    planning_s: float
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "action": self.action,
            "label": self.label,
            "effect": self.check.effect,
            "evidence": dict(self.check.evidence),
            "reason": self.check.reason,
            "hand": self.hand,
            "init": list(self.init),
            "goal": list(self.goal),
            "status": self.status,
            "skeleton": list(self.skeleton),
            "planning_s": round(self.planning_s, 3),
            "message": self.message,
        }


def _fmt(atom: Sequence[str]) -> str:
    return "(" + " ".join(atom) + ")"


def goal_holds(goal_atom: Sequence[str], facts: Sequence[Sequence[str]]) -> bool:
    """A goal atom holds in ``facts``; one with its grasp argument left open (``("holding", "mug")``)
    holds when a fact extends it."""
    g = tuple(goal_atom)
    return any(tuple(f)[: len(g)] == g for f in facts)


def observed_problem(problem: Any, facts: Sequence[Sequence[str]], held: tuple[str, str] | None) -> Any:
    """``problem`` with init ``facts`` (hand atoms replaced by the observed hand: ``held`` = (object,
    grasp symbol) or None for an empty hand) and the goal atoms that do not hold there."""
    init = [tuple(f) for f in facts if f[0] not in (HAND_EMPTY, HOLDING)]
    init.append((HOLDING, *held) if held is not None else (HAND_EMPTY,))
    init = list(dict.fromkeys(init))
    goal = tuple(g for g in problem.goal if not goal_holds(g, init))
    return dataclasses.replace(problem, init=tuple(init), goal=goal)


def _takes(backend: Any, keyword: str) -> bool:
    """The backend's ``execute`` takes ``keyword`` (by name or through ``**kwargs``)."""
    try:
        params = inspect.signature(backend.execute).parameters
    except (TypeError, ValueError):
        return False
    return keyword in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())



@dataclass(frozen=True)
class ClosedLoop:
    """Closed-loop execution of a ``Solution`` (see the module docstring). ``replan``: the planner for
    observed problems; ``n_points`` / ``noise_sigma_m``: the perception of the effect checks (those of
    the solve); ``lift_m``: a pick's lift (a held object rises with it); ``seed``: of the clouds' draws;
    ``in_hand``: the ``Corrections`` whose ``in_hand_tolerance_m`` says how far a picked object may sit
    from where the plan holds it before its placement is retargeted, and whose ``touch_min_points`` which
    placements are tight enough to care (None: the in-hand check is off); ``placed_target``: the same for
    the check of a placed target before a tight placement onto it (``placed_target_tolerance_m``; None:
    off)."""

    replan: Replan
    n_points: int = 2000
    noise_sigma_m: float = 0.0
    lift_m: float = 0.12
    seed: int = 0
    in_hand: Any = None
    placed_target: Any = None

    def __call__(self, solution: Any, replans: int) -> Any:
        return _Run(self, solution, int(replans)).run()


class _Run:
    """One closed-loop execution: the backend, the believed facts, the last seen clouds, the records."""

    def __init__(self, loop: ClosedLoop, solution: Any, budget: int):
        self.loop, self.solution, self.budget = loop, solution, budget
        self.backend = solution.backend
        self.problem = solution.problem
        self.rng = np.random.default_rng(loop.seed)
        self.judge_kw = _takes(self.backend, "check_goal")
        self.settle_kw = _takes(self.backend, "settle_s")
        self.outcomes: list[Any] = []
        self.judged = False
        self.records: list[ReplanRecord] = []
        self.checks: list[dict[str, Any]] = []
        self.facts: list[tuple[str, ...]] = [tuple(a) for a in self.problem.init]
        self.achieved: list[tuple[str, ...]] = []  # relations the run made (re-checked before a replan)
        self.placed: set[str] = set()  # objects an executed skill of the run set down (its effect seen)
        self.readapted: set[str] = set()  # placed targets the rest of the plan was adapted to as seen
        self.in_hand_clouds: dict[str, Any] = {}  # picked object -> its cloud before the pick, TCP frame
        obs = self.obs = self.backend.observe()
        self.clouds = self._perceive(obs)
        self.seen = dict(self.clouds)  # the last seen cloud of every object (one out of sight keeps its last)
        self.floor_z = floor_height(self.clouds) if self.clouds else 0.0

    def _perceive(self, obs: Any) -> dict[str, Any]:
        try:
            return segment_point_clouds(
                obs, self.loop.n_points, noise_sigma_m=self.loop.noise_sigma_m, rng=self.rng, skip_missing=True
            )
        except ObjectNotVisibleError:  # pragma: no cover - skip_missing never raises it
            return {}

    def _execute(self, commands: Sequence[Any], judge: bool) -> None:
        # Between skills the arm goes on at once, as in one open-loop call: observing must not change what
        # the robot does. With a backend's hold after each skill (1 s in PyBullet) a frame ended 8 deg
        # tilted in its stand and the tool's hang missed it (a development seed; without the holds 1.8 deg).
        if judge or not self.judge_kw:
            out = self.backend.execute(list(commands))
        elif self.settle_kw:
            out = self.backend.execute(list(commands), check_goal=False, settle_s=0.0)
        else:
            out = self.backend.execute(list(commands), check_goal=False)
        self.outcomes.append(out)
        self.judged = judge or not self.judge_kw

    def run(self) -> Any:
        plan = self.solution.plan
        i, n_exec, open_first = 0, 0, False
        while i < len(plan.steps):
            step, action = plan.steps[i], plan.skeleton.actions[i]
            commands = tuple(step.commands)
            placed = self._placed_target(plan, i)
            if placed is not None and "T_correction" in placed:
                T_correction = placed.pop("T_correction")
                readapted = self._readapted(placed)
                if readapted is not None:
                    plan, i = readapted, 0
                else:
                    plan = retargeted(plan, i, T_correction, side="world")
                step, action = plan.steps[i], plan.skeleton.actions[i]
                commands = tuple(step.commands)
            if open_first:
                commands = (GripperCommand(False), *commands)
                open_first = False
            self._execute(commands, judge=i == len(plan.steps) - 1)
            before = self.clouds
            obs = self.obs = self.backend.observe()
            self.clouds = self._perceive(obs)
            self.seen.update(self.clouds)
            check = self._check(action, before, obs)
            entry = {"step": n_exec, "action": str(action), **check.to_dict()}
            if placed is not None:
                entry["placed_target"] = placed
            self.checks.append(entry)
            n_exec += 1
            if check.seen:
                self._apply(action)
                self._carry(step, action, before)
                D = self._in_hand(plan, i, before, obs, entry)
                if D is not None:
                    plan = retargeted(plan, i + 1, D)
                i += 1
                continue
            if len(self.records) >= self.budget:
                i += 1  # no replans left: the rest of the plan runs as planned
                continue
            held = self._hand(action, obs)
            new = self._replan(n_exec - 1, step, action, check, obs, held)
            if new is None:
                i += 1
                continue
            if new.status.value != "SOLVED" or new.plan is None:
                break
            plan, i = new.plan, 0
            open_first = held is None and obs.gripper_width < OPEN_WIDTH_M
        if not self.judged:
            self._execute((), judge=True)
        return self._outcome()

    def _replan(
        self, n_step: int, step: Any, action: Any, check: EffectCheck, obs: Any, held: tuple[str, str] | None
    ) -> Any:
        """Plan the rest from the observed state (None where no goal atom is left); the replan is recorded,
        and the believed facts become its init."""
        new_problem = observed_problem(self.problem, self._still_seen(obs), held)
        if not new_problem.goal:
            return None
        new = self.loop.replan(new_problem, dict(self.seen))
        self.records.append(
            ReplanRecord(
                n_step,
                str(action),
                step.label,
                check,
                "empty" if held is None else f"holding {held[0]}",
                tuple(_fmt(a) for a in new_problem.init),
                tuple(_fmt(a) for a in new_problem.goal),
                new.status.value,
                tuple(new.skeleton),
                float(new.timings.get("planning_total", 0.0)),
                new.messages[-1] if new.messages else "",
            )
        )
        if new.status.value == "SOLVED" and new.plan is not None:
            self.facts = list(new_problem.init)
        return new

    def _in_hand(
        self, plan: Any, i: int, before: Mapping[str, Any], obs: Any, entry: dict[str, Any]
    ) -> np.ndarray | None:
        """After the pick ``plan.steps[i]`` whose effect was seen: :func:`in_hand_correction` (its fit
        recorded in the pick's ``entry`` as ``in_hand``)."""
        fit, D = in_hand_correction(self.loop.in_hand, plan, i, self._mode, before, self.clouds, obs)
        if fit is not None:
            entry["in_hand"] = fit
        return D

    def _placed_target(self, plan: Any, i: int) -> dict[str, Any] | None:
        """Before ``plan.steps[i]``: :func:`placed_target_fit` onto an object this run set down earlier."""
        return placed_target_fit(self.loop.placed_target, plan, i, self._mode, self.placed, self.clouds, self.obs)

    def _mode(self, action: Any) -> str:
        return self._operator(action).mode

    def _carry(self, step: Any, action: Any, before: Mapping[str, Any]) -> None:
        """After a pick whose effect was seen: the object as the plan carries it (its cloud seen before the
        pick, in the frame of the TCP at the grasp as executed), for a later re-adaptation."""
        name = action.objects[0]
        if self._mode(action) == HAND_OBJECT and before.get(name) is not None:
            self.in_hand_clouds[name] = before[name].moved(np.linalg.inv(grasp_set_point(step)))

    def _readapted(self, placed: dict[str, Any]) -> Any:
        """The rest of the plan adapted again, to the placed target as seen now (``placed``: its fit, which
        gets ``readapted``: the replan's status), the held object as the plan carries it; None where that
        is not planned (once per target) or fails -- the placement is then moved rigidly instead."""
        target = placed["target"]
        held = [f for f in self.facts if f[0] == HOLDING and len(f) > 2]
        if target in self.readapted or not held or held[0][1] not in self.in_hand_clouds:
            return None
        self.readapted.add(target)
        name, grasp = held[0][1], held[0][2]
        new_problem = observed_problem(self.problem, self._still_seen(self.obs), (name, grasp))
        if not new_problem.goal:
            return None
        carried = self.in_hand_clouds[name].moved(np.asarray(self.obs.T_world_ee, dtype=float))
        new = self.loop.replan(new_problem, dict(self.seen), {name: carried})
        placed["readapted"] = new.status.value
        placed["readapt_planning_s"] = round(float(new.timings.get("planning_total", 0.0)), 3)
        if new.status.value != "SOLVED" or new.plan is None:
            return None
        self.facts = list(new_problem.init)
        return new.plan

    def _operator(self, action: Any) -> Any:
        return self.problem.domain.operator(action.operator)

    def _check(self, action: Any, before: Mapping[str, Any], obs: Any) -> EffectCheck:
        op = self._operator(action)
        if op.mode == HAND_OBJECT:
            name = action.objects[0]
            return check_held(
                name,
                self.clouds.get(name),
                obs.T_world_ee,
                obs.gripper_width,
                cloud_before=before.get(name),
                lift_m=self.loop.lift_m,
            )
        held, target = action.objects[:2]
        return check_relation(op.relation, held, target, self.clouds, obs.T_world_ee, floor_z=self.floor_z)

    def _apply(self, action: Any) -> None:
        """The facts after ``action``'s effect was seen (the domain's add / delete lists)."""
        op = self._operator(action)
        hand = (HAND_EMPTY, HOLDING)
        if op.mode == HAND_OBJECT:
            self.facts = [f for f in self.facts if f[0] not in hand] + [(HOLDING, action.objects[0], *action.symbols)]
        else:
            rel = (op.relation, *action.objects[:2])
            self.facts = [f for f in self.facts if f[0] not in hand] + [rel, (HAND_EMPTY,)]
            self.achieved.append(rel)
            self.placed.add(action.objects[0])

    def _hand(self, action: Any, obs: Any) -> tuple[str, str] | None:
        """(object, grasp symbol) when the object of the failed skill is still seen at the fingers, else None
        (also where the fingers stand open: an object let go that leans on them is not held)."""
        if self._operator(action).mode == HAND_OBJECT:
            return None  # the pick's effect (this very check) was not seen: the fingers are opened first
        if obs.gripper_width >= OPEN_WIDTH_M:
            return None
        name = action.objects[0]
        at_hand = check_held(name, self.clouds.get(name), obs.T_world_ee, obs.gripper_width)
        return (name, action.symbols[0]) if at_hand.seen and action.symbols else None

    def _still_seen(self, obs: Any) -> list[tuple[str, ...]]:
        """The facts, less the relations the run made that the clouds no longer show."""
        out = []
        for f in self.facts:
            if f in self.achieved:
                c = check_relation(f[0], f[1], f[2], self.seen, obs.T_world_ee, floor_z=self.floor_z)
                if not c.seen:
                    self.achieved.remove(f)
                    continue
            out.append(f)
        return out

    def _outcome(self) -> Any:
        last = self.outcomes[-1]
        messages = tuple(m for o in self.outcomes for m in getattr(o, "messages", ()))
        steps = tuple(s for o in self.outcomes for s in getattr(o, "steps", ()))
        info = dict(getattr(last, "info", {}) or {})
        info["replans"] = [r.to_dict() for r in self.records]
        info["effect_checks"] = list(self.checks)
        return Outcome(bool(last.success), messages, steps, info)
