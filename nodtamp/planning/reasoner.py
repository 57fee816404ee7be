"""Skill reasoning (paper Sec. 4.2, Algorithm 2): choose one demo per skeleton step by uniform-cost search.

The cost of a binding ``(d_1, ..., d_n)`` is ``sum_i ||z_eff(acc) - z_pre(d_i)||`` -- each step's pre
constraints against the accumulated constraints of the steps before (for an object-object step, the
grasp its demo used against the grasp the chosen pick produced) -- plus a goal term: for every goal
relation the plan produces, the distance of the produced constraint to the nearest *demonstrated*
constraint of that relation (zero when the final skill is a demo that achieved exactly that relation;
it lets a user-supplied goal feature, or a library with several ways of reaching a relation, pull the
search).

Successors are expanded lazily from each step's :class:`~nodtamp.planning.streams.StepStream`: a popped
node pushes its cheapest untried child and, alongside, its next sibling, so the search never scores more
candidates than it needs (the classic lazy-successor UCS; optimal because costs are non-negative and each
stream yields in non-decreasing cost order).
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.planning.streams import Candidate, ConstraintState, StepStream
from nodtamp.skills import Constraint

__all__ = ["Binding", "CostTable", "goal_references", "random_binding", "solve_binding"]


@dataclass(frozen=True, eq=False)
class CostTable:
    """Pairwise compatibility of consecutive related steps (for the heatmap of the paper's Fig. 5).

    ``rows``: labels of the candidates of step ``step_from`` (the one that produced the constraint);
    ``cols``: labels of step ``step_to``; ``costs`` (len(rows), len(cols)) feature distances of
    ``step_to``'s pre constraint to ``step_from``'s effect.
    """

    step_from: int
    step_to: int
    rows: tuple[str, ...]
    cols: tuple[str, ...]
    costs: np.ndarray

    def to_dict(self) -> dict:
        return {
            "step_from": self.step_from,
            "step_to": self.step_to,
            "rows": list(self.rows),
            "cols": list(self.cols),
            "costs": np.round(self.costs, 6).tolist(),
        }


@dataclass(frozen=True, eq=False)
class Binding:
    """The reasoner's answer: one candidate per step, the total cost (step costs + goal term), how many
    search nodes were expanded, and the full cost tables."""

    candidates: tuple[Candidate, ...]
    cost: float
    goal_cost: float
    expanded: int
    tables: tuple[CostTable, ...] = field(default=())

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(c.label for c in self.candidates)


MAX_FEATURE_DISTANCE = 2.0  # descriptors are unit vectors: their distance is at most 2

GoalFeatures = Mapping[tuple[str, str], Sequence[Constraint]]
"""Goal scene pair (e.g. ``("mug_0", "cabinet")``) -> reference constraints the produced one is compared to."""


def goal_references(problem: Any, library: Iterable[Any]) -> dict[tuple[str, str], list[Constraint]]:
    """Goal relation (obj, target) -> the library's effect constraints of demos that produced a relation
    between objects of the same categories (the reasoner's goal term). ``problem``: anything with
    ``objects`` (name -> category) and ``scene_goal`` (atoms such as ``("in", "mug_0", "cabinet")``)."""
    refs: dict[tuple[str, str], list[Constraint]] = {}
    cats = problem.objects
    for atom in problem.scene_goal:
        if len(atom) != 3:
            continue
        _, a, b = atom
        for s in library:
            for c in s.eff:
                if len(s.params) == 2 and (s.categories[s.params[0]], s.categories[s.params[1]]) == (
                    cats.get(a),
                    cats.get(b),
                ):
                    refs.setdefault((a, b), []).append(c)
    return refs


def _goal_cost(state: ConstraintState, goal_features: GoalFeatures | None) -> float:
    if not goal_features:
        return 0.0
    total = 0.0
    for pair, refs in goal_features.items():
        c = state.get(pair)
        if c is None or not refs:
            continue
        ok = [r for r in refs if r.category == c.category and r.z.shape == c.z.shape]
        # A relation of another NDF category than every reference is as far as features get apart.
        total += min(c.distance(r) for r in ok) if ok else MAX_FEATURE_DISTANCE
    return total


def cost_tables(streams: Sequence[StepStream]) -> tuple[CostTable, ...]:
    """For each step with a pre constraint, the distances to every candidate effect of the latest earlier
    step that produces the same scene pair."""
    tables = []
    for j, sj in enumerate(streams):
        pairs = {
            pair
            for i in range(len(sj.skills))
            for pair in (
                tuple(p if p == "gripper" else sj.bindings[i][p] for p in c.pair) for c in sj.skills[i].pre
            )
        }
        for pair in sorted(pairs):
            src = None
            for i in range(j - 1, -1, -1):
                si = streams[i]
                if any(
                    tuple(p if p == "gripper" else si.bindings[k][p] for p in c.pair) == pair
                    for k in range(len(si.skills))
                    for c in si.skills[k].eff
                ):
                    src = i
                    break
            if src is None:
                continue
            si = streams[src]
            costs = np.zeros((len(si.skills), len(sj.skills)))
            for a in range(len(si.skills)):
                eff = {
                    tuple(p if p == "gripper" else si.bindings[a][p] for p in c.pair): c for c in si.skills[a].eff
                }
                costs[a] = [sj.cost(b, eff) for b in range(len(sj.skills))]
            tables.append(
                CostTable(src, j, tuple(s.label for s in si.skills), tuple(s.label for s in sj.skills), costs)
            )
    return tuple(tables)


def solve_binding(
    streams: Sequence[StepStream],
    goal_features: GoalFeatures | None = None,
    initial_state: ConstraintState | None = None,
    *,
    max_expansions: int = 100_000,
    with_tables: bool = True,
) -> Binding | None:
    """Uniform-cost search over one candidate per step; None when a step has no candidate."""
    if not streams:
        raise InvalidInputError("streams", "an empty skeleton", "at least one step")
    tie = itertools.count()
    state0 = dict(initial_state or {})
    # Node: (g, tie, depth, chosen, state, sibling iterator of the last choice or None)
    heap: list = []
    root_iter = streams[0].candidates(state0)

    def push_from(it: Iterator[Candidate], g_parent: float, depth: int, chosen: tuple, state: dict) -> None:
        cand = next(it, None)
        if cand is None:
            return
        new_state = streams[depth].apply(cand, state)
        g = g_parent + cand.cost
        heapq.heappush(heap, (g, next(tie), depth + 1, chosen + (cand,), new_state, it, g_parent, state))

    def tables() -> tuple[CostTable, ...]:
        return cost_tables(streams) if with_tables else ()

    push_from(root_iter, 0.0, 0, (), state0)
    expanded = 0
    n = len(streams)
    while heap and expanded < max_expansions:
        g, _, depth, chosen, state, it, g_parent, parent_state = heapq.heappop(heap)
        expanded += 1
        # The sibling (next candidate of the same step after the same parent) becomes reachable now.
        push_from(it, g_parent, depth - 1, chosen[:-1], parent_state)
        if depth == n + 1:  # a complete binding whose goal term is already in g
            return Binding(chosen, g, _goal_cost(state, goal_features), expanded, tables())
        if depth == n:
            goal = _goal_cost(state, goal_features)
            if goal == 0.0:  # nothing cheaper can be left on the heap
                return Binding(chosen, g, 0.0, expanded, tables())
            # Re-queue with the goal term so complete bindings compete on their full cost.
            heapq.heappush(heap, (g + goal, next(tie), n + 1, chosen, state, iter(()), g + goal, state))
            continue
        push_from(streams[depth].candidates(state), g, depth, chosen, state)
    return None


def random_binding(streams: Sequence[StepStream], rng: np.random.Generator) -> Binding:
    """One uniformly random candidate per step (the ``o-sr`` ablation: no skill reasoning)."""
    state: dict = {}
    chosen, total = [], 0.0
    for s in streams:
        cands = list(s.candidates(state))
        cand = cands[int(rng.integers(len(cands)))]
        total += cand.cost
        state = s.apply(cand, state)
        chosen.append(cand)
    goal = 0.0
    return Binding(tuple(chosen), total + goal, goal, len(streams), cost_tables(streams))
