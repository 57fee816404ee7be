"""Skeletons: sequences of grounded operators from unified-planning planners, with blocking.

``SkeletonGenerator(domain, problem)`` yields :class:`Skeleton` s best-first (fewest steps first):

* ``planner="symk"`` (default): SymK top-k (``AnytimePlanner(name="symk", params={"number_of_plans": k,
  "loopless": True})``, its search forward only: :data:`SYMK_SEARCH`); the k plans of one call are handed
  out fewest steps first (among plans as short, Fast Downward's first), and when they are used up the
  planner is called again with twice the k (already handed-out skeletons are skipped), until it returns
  fewer plans than asked for. Each replanning first asks Fast Downward (lama-first) whether any
  plan exists: SymK 1.6's top-k search does not stop on unsolvable tasks that the translator cannot
  prune (it runs into its timeout), Fast Downward proves them unsolvable in a fraction of a second.
  Fast Downward's plan is handed out first, before SymK runs (``lazy_top_k``): most solves need only
  their first skeleton, and SymK's run (0.5-0.7 s on the tabletop problems) is then spared. On every
  shipped problem lama-first's plan is as short as SymK's shortest; a shorter SymK plan found later is
  still handed out before longer ones;
* ``planner="fast-downward"`` (lama-first): one plan per ``OneshotPlanner`` call; a new one only comes
  after ``block``. (up-fast-downward 1.0's ``fast-downward-opt`` builds a helper action in the global
  unified-planning environment and fails on problems of any other one, so it is not offered.)

``block(action)`` forbids a grounded action from then on: the static fact ``(blocked-<operator> args)``
joins the problem's init (every operator's precondition has ``(not (blocked-<operator> ...))``), queued
skeletons containing it are dropped and the next request replans. The caller blocks what it could not
bind and asks for the next skeleton.

No skeleton is an exception, :class:`NoSkeletonError` (a ``NodTampError``): ``next()`` raises it when no
(further) skeleton exists, and so does the constructor when the goal is unreachable even ignoring delete
effects. Its message names the goal atoms no operator can achieve and why -- computed by the relaxed
reachability check of ``nodtamp.planning.reachability`` (delete relaxation; negated non-static
conditions count as true), not from the planner's output. Iterating the generator (``for sk in gen``)
simply stops instead.

Planner runs are made reproducible: the planners' PDDL translator is Python in a subprocess, and its
set iteration order (so the SAS+ variable order, so SymK's BDD sizes) followed that subprocess's random
hash seed. Measured on TableClearHard: under one seed in six, SymK's top-8 search took over 60 s instead
of 0.9 s. Every planner call therefore runs with ``PYTHONHASHSEED=0``
(:data:`nodtamp.planning.planner_runs.PLANNER_HASH_SEED`).

Each planner call also writes its translator output (``output.sas``) into a directory of its own. The
planners' driver puts it in the current directory by default, so two trial workers planning at once in
one folder overwrote each other's file: under ``nodtamp eval --workers 2`` one TableClearHard trial got
"UNSOLVABLE_INCOMPLETELY" with nothing blocked, and did not fail when run alone.
"""

from __future__ import annotations

import os
import tempfile
import time
import warnings
from collections.abc import Sequence
from typing import Any

from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.planning.domain import SymbolicDomain
from nodtamp.planning.ground_action import GroundAction, Skeleton
from nodtamp.planning.planner_runs import PLANNER_HASH_SEED, fast_downward_class, fixed_hash_seed
from nodtamp.planning.problem import Atom, Problem
from nodtamp.planning.reachability import format_atom, relaxed_reachability, unreachable_message
from nodtamp.planning.up import UPDomain

__all__ = [
    "PLANNER_HASH_SEED",
    "PLANNERS",
    "GroundAction",
    "NoSkeletonError",
    "Skeleton",
    "SkeletonGenerator",
]

PLANNERS = ("symk", "fast-downward")
MAX_K = 1024
# SymK's top-k search, forward only (up-symk's default, symk_bd, is bidirectional). The bidirectional search
# steps in whichever direction its last steps took less time, so a run's course depends on the machine's
# load, and its backward half of the loopless search does not end on the tabletop domain: asked for more
# plans than a problem has, symk_bw ran into its limit on 10 of 10 TableClearHard runs, symk_bd on 6 of
# 54 runs over the shipped problems (one process at a time; two trials planning at once, nearly every
# TableClearHard trial that asked for its second skeleton), symk_fw on none, as fast (0.5-1.1 s).
SYMK_SEARCH = "symk_fw(simple=true,plan_selection=top_k(num_plans={k},dump_plans=true),bound=infinity)"
# Seconds one SymK run may take (the shipped problems' top-k runs take 1-2 s; a stuck run is retried once).
SYMK_RUN_S = 20.0
class NoSkeletonError(NodTampError):
    """No (further) skeleton reaches the goal. ``problem``: its name; ``unreachable``: goal atoms the
    relaxed check cannot reach; ``reasons``: one line per such atom; ``blocked``: the blocked actions."""

    def __init__(
        self,
        problem: str,
        message: str,
        unreachable: Sequence[Atom] = (),
        reasons: Sequence[str] = (),
        blocked: Sequence[GroundAction] = (),
    ):
        self.problem, self.unreachable, self.reasons = problem, tuple(unreachable), tuple(reasons)
        self.blocked = tuple(blocked)
        super().__init__(message)


# ================================================================================================ generator


class SkeletonGenerator:
    """Skeletons for ``problem`` over ``domain``, best-first, lazily (see the module docstring).

    Args:
        domain: the ``SymbolicDomain`` (usually ``problem.domain``).
        problem: a ``Problem``.
        planner: ``"symk"`` (top-k, default) or ``"fast-downward"`` (lama-first).
        k: plans per SymK call (doubled whenever a call brings nothing new).
        timeout_s: per planner call (None: no limit).
        lazy_top_k: hand out Fast Downward's plan for the current blocked actions before running SymK
            (False: run SymK at once and hand its plans out fewest steps first).

    Raises ``NoSkeletonError`` at construction if the goal fails the relaxed reachability check.
    ``stats``: planner ``calls`` and their total ``planner_s``; ``blocked``: the blocked actions.
    """

    def __init__(
        self,
        domain: SymbolicDomain,
        problem: Problem,
        planner: str = "symk",
        k: int = 8,
        timeout_s: float | None = 60.0,
        lazy_top_k: bool = True,
    ):
        if planner not in PLANNERS:
            raise UnknownNameError("skeleton planner", planner, PLANNERS)
        if int(k) < 1:
            raise InvalidInputError("k", k, "an integer >= 1")
        self.domain, self.problem, self.planner, self.k = domain, problem, planner, int(k)
        self.timeout_s = timeout_s
        self.lazy_top_k = bool(lazy_top_k)
        self.up = UPDomain(domain)
        self.blocked: list[GroundAction] = []
        self.stats = {"calls": 0, "planner_s": 0.0}
        self._queue: list[Skeleton] = []
        self._given: set[tuple[GroundAction, ...]] = set()
        self._exhausted = False
        self._k_next = self.k
        self._note = ""
        # The blocked actions of the last one-shot call that found a plan, and that plan: a SymK run on the
        # same blocked facts (after widen()) needs no solvability probe.
        self._solvable: tuple[tuple[GroundAction, ...], Skeleton] | None = None
        # The blocked actions for which Fast Downward's plan was handed out ahead of SymK (lazy_top_k).
        self._probe_served: tuple[GroundAction, ...] | None = None
        self._ops = {op.name: op for op in domain.operators}
        r = relaxed_reachability(domain, problem, up=self.up)
        if not r.ok:
            raise NoSkeletonError(problem.name, unreachable_message(problem, r), r.unreachable, r.reasons)

    # ------------------------------------------------------------------------------------------ protocol

    def __iter__(self) -> SkeletonGenerator:
        return self

    def __next__(self) -> Skeleton:
        try:
            return self.next()
        except NoSkeletonError:
            raise StopIteration from None

    def next(self) -> Skeleton:
        """The next skeleton; ``NoSkeletonError`` when none is left."""
        while True:
            while self._queue:
                sk = self._queue.pop(0)
                if sk.actions in self._given or any(sk.contains(b) for b in self.blocked):
                    continue
                self._given.add(sk.actions)
                return sk
            if self._exhausted or not self._replan():
                raise self._no_more()

    def block(self, action: GroundAction) -> None:
        """Forbid ``action`` from now on (a static ``blocked-...`` fact; replans on the next request)."""
        if action.operator not in self._ops:
            raise UnknownNameError("operator", action.operator, self._ops)
        if action not in self.blocked:
            self.blocked.append(action)
            self._queue = [s for s in self._queue if not s.contains(action)]
            self._exhausted = False
            self._k_next = self.k

    def widen(self) -> None:
        """Ask SymK's top-k search from now on and re-open the search. A skeleton set aside without blocking
        any of its actions (a neighbour in the way of one of them) needs the same actions in another
        order, which a one-shot planner gives again only after the blocked facts change."""
        if self.planner != "symk":
            self.planner = "symk"
            self._exhausted = False
            self._k_next = self.k

    # ------------------------------------------------------------------------------------------ planning

    def up_problem(self) -> Any:
        """The unified-planning problem with the current blocked facts."""
        up = self.up
        em = up.env.expression_manager
        p = up.new_problem(self.problem.name)
        objs = {}
        from unified_planning.model import Object, Variable

        for name, cat in self.problem.objects.items():
            objs[name] = Object(name, up.types[cat], up.env)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # objects named like their type (cabinet - cabinet)
            p.add_objects(list(objs.values()))
        every = {**objs, **up.constants}
        for atom in (*self.problem.init, *(b.blocked_atom for b in self.blocked)):
            p.set_initial_value(up.fluents[atom[0]](*[every[a] for a in atom[1:]]), True)
        for atom in self.problem.goal:
            fl = up.fluents[atom[0]]
            args = [every[a] for a in atom[1:]]
            missing = fl.signature[len(args) :]
            if missing:
                vs = [Variable(f"goal_{i}_{q.name}", q.type, up.env) for i, q in enumerate(missing)]
                p.add_goal(em.Exists(fl(*args, *vs), *vs))
            else:
                p.add_goal(fl(*args))
        return p

    def _replan(self) -> bool:
        """Call the planner; queue the new skeletons; False when it found nothing new (exhausted)."""
        problem = self.up_problem()
        t0 = time.perf_counter()
        try:
            with fixed_hash_seed():
                return self._replan_with(problem)
        finally:
            self.stats["planner_s"] += time.perf_counter() - t0

    def _replan_with(self, problem: Any) -> bool:
        if self.planner == "symk":
            return self._replan_symk(problem)
        plan, status = self._oneshot(problem, self.planner)
        self._exhausted = True  # one plan per set of blocked actions; block() re-opens
        if plan is not None:
            self._solvable = (tuple(self.blocked), plan)
        if plan is None:
            self._note = f"{self.planner}: {status}"
            return False
        new = [plan] if plan.actions not in self._given else []
        self._queue.extend(new)
        return bool(new)

    def _oneshot(self, problem: Any, name: str) -> tuple[Skeleton | None, str]:
        self.stats["calls"] += 1
        if name != "fast-downward":
            raise UnknownNameError("one-shot planner", name, ["fast-downward"])
        with fast_downward_class()() as pl:
            res = pl.solve(problem, timeout=self.timeout_s)
        return (None if res.plan is None else self._to_skeleton(res.plan)), res.status.name

    def _replan_symk(self, problem: Any) -> bool:
        # SymK's top-k search can run until its timeout on unsolvable tasks the translator does not
        # prune, so Fast Downward (lama-first, fractions of a second) first proves or disproves a plan --
        # unless a one-shot call on the same blocked facts already found one (a skeleton widened to top-k).
        if self._solvable is not None and self._solvable[0] == tuple(self.blocked):
            probe, status = self._solvable[1], "SOLVED"
        else:
            probe, status = self._oneshot(problem, "fast-downward")
            if probe is not None:
                self._solvable = (tuple(self.blocked), probe)
        if probe is None:
            self._exhausted = True
            self._note = f"fast-downward: {status}"
            return False
        if self.lazy_top_k and self._probe_served != tuple(self.blocked):
            self._probe_served = tuple(self.blocked)
            if probe.actions not in self._given and not any(probe.contains(b) for b in self.blocked):
                self._queue.append(probe)
                return True
        while True:
            asked = self._k_next
            plans, complete = self._symk_plans(problem, asked)
            if not complete and all(s.actions in self._given for s in plans):
                # A SymK run now and then gives nothing until its timeout, where the next run of the same
                # task answers in 1-2 s (measured: the first run of two processes started together, both
                # 61 s and empty, the second 1.5-1.9 s), or stalls after the plans already given (a
                # clean-clone `make test` once stopped at 20 s with only the first order); one more try,
                # keeping what either run gave.
                self.stats["symk_retries"] = self.stats.get("symk_retries", 0) + 1
                again, complete = self._symk_plans(problem, asked)
                plans = plans + [s for s in again if s not in plans]
            if not plans:
                plans = [probe]
                complete = False
            # Fewest steps first; among plans as short, the one-shot planner's first (SymK's order among
            # equals follows its search direction).
            plans.sort(key=lambda sk: (len(sk), sk != probe))
            if not complete:
                self._note = f"a SymK run stopped at its {self._symk_timeout():g} s limit"
            new = [s for s in plans if s.actions not in self._given]
            self._queue.extend(new)
            if new:
                # Fewer plans than asked from a run that completed: SymK gave every plan there is. A run
                # stopped at its time limit says nothing about the rest, so the next request runs SymK
                # again (measured under load: a run stalled after the first plan on 4 of 14 TableClearHard
                # trials, which then had only that one order to try).
                if len(plans) < asked and complete:
                    self._exhausted = True
                return True
            if len(plans) < asked or not complete or asked >= MAX_K:
                self._exhausted = True
                return False
            self._k_next = min(MAX_K, asked * 2)

    def _symk_timeout(self) -> float:
        return SYMK_RUN_S if self.timeout_s is None else min(self.timeout_s, SYMK_RUN_S)

    def _symk_plans(self, problem: Any, asked: int) -> tuple[list[Skeleton], bool]:
        """Up to ``asked`` distinct skeletons from one SymK top-k run (at most :data:`SYMK_RUN_S` seconds)
        and whether the run completed (no timeout, no crash)."""
        plans: list[Skeleton] = []
        complete = True
        self.stats["calls"] += 1
        timeout = self._symk_timeout()
        try:
            with tempfile.TemporaryDirectory(prefix="nodtamp-symk-") as sas_dir:
                params = {
                    "number_of_plans": asked,
                    "loopless": True,
                    "symk_anytime_search_config": SYMK_SEARCH.format(k=asked),
                    "symk_driver_options": ["--sas-file", os.path.join(sas_dir, "output.sas")],
                }
                with self.up.env.factory.AnytimePlanner(name="symk", params=params) as pl:
                    for res in pl.get_solutions(problem, timeout=timeout):
                        if res.status.name == "TIMEOUT":
                            complete = False
                        if res.plan is not None:
                            sk = self._to_skeleton(res.plan)
                            if sk not in plans:
                                plans.append(sk)
        except Exception as e:  # noqa: BLE001 -- a crashed or killed SymK run: keep what it gave
            complete = False
            self._note = f"symk stopped: {type(e).__name__}: {str(e).splitlines()[0][:200]}"
        return plans, complete

    def _to_skeleton(self, plan: Any) -> Skeleton:
        acts = []
        for ai in plan.actions:
            op = self._ops[ai.action.name]
            vals = [p.object().name for p in ai.actual_parameters]
            n = len(op.categories)
            acts.append(GroundAction(op.name, op.skill, tuple(vals[:n]), tuple(vals[n:])))
        return Skeleton(tuple(acts))

    def _no_more(self) -> NoSkeletonError:
        r = relaxed_reachability(self.domain, self.problem, self.blocked, up=self.up)
        blocked = ", ".join(b.pddl for b in self.blocked) or "none"
        if not r.ok:
            msg = unreachable_message(self.problem, r) + f"\n  blocked actions: {blocked}"
            return NoSkeletonError(self.problem.name, msg, r.unreachable, r.reasons, self.blocked)
        tried = len(self._given)
        goal = " ".join(format_atom(a) for a in self.problem.goal)
        msg = (
            f"no further skeleton for problem {self.problem.name!r} (goal {goal}): {tried} skeleton(s) given, "
            f"blocked actions: {blocked}; every goal atom is reachable when deletes are ignored, so the "
            "remaining plans are cut by the blocked actions or the goal atoms conflict"
        )
        if self.planner != "symk":
            msg += f" ({self.planner} gives one skeleton per set of blocked actions; use planner='symk' for top-k)"
        if self._note:
            msg += f" [{self._note}]"
        return NoSkeletonError(self.problem.name, msg, (), (), self.blocked)
