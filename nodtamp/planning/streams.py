"""Streams: per skeleton step, a lazy generator of candidate demos ordered by constraint-feature distance.

A skeleton step (a grounded operator such as ``pick mug_0``) can be carried out by any demo skill that
implements the operator (and, with constraint symbols, whose constraint falls in the step's symbol). Which
of them fits best depends on what the steps before have done: an object-object step's pre constraint
``(gripper, held)`` should be close, in NDF feature space, to the ``(gripper, held)`` constraint the pick
that grasped the object produced (paper Sec. 4.2, "skill reasoning"). The stream for a step therefore
takes the accumulated constraint state and yields its candidates cheapest first.

``ConstraintIndex`` is the nearest-neighbour index over the pre-constraint features of a step's
candidates (a KD-tree on the flattened features; libraries of hundreds of demos stay fast), so the
stream never sorts the whole candidate set unless it is asked for all of it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.planning.domain import candidate_labels
from nodtamp.skills import GRIPPER, Constraint, Skill

__all__ = [
    "Candidate",
    "ConstraintIndex",
    "ConstraintState",
    "StepStream",
    "bind_skill",
    "scene_pair",
    "step_skills",
]

ConstraintState = Mapping[tuple[str, str], Constraint]
"""Accumulated constraints of the chosen skills, keyed by *scene* pair (e.g. ``("gripper", "mug_0")``)."""


@dataclass(frozen=True, eq=False)
class Candidate:
    """One demo skill for one step: ``skill``, its parameter -> scene-object ``bindings``, and the
    ``cost`` of choosing it after the accumulated constraints (sum of its pre constraints' feature
    distances to the matching accumulated ones; pre constraints with nothing accumulated cost 0)."""

    skill: Skill
    bindings: Mapping[str, str]
    cost: float

    @property
    def label(self) -> str:
        return self.skill.label


def bind_skill(skill: Skill, objects: Sequence[str]) -> dict[str, str]:
    """Skill parameter -> scene object, by position (``pick mug_0`` binds the pick's only parameter)."""
    if len(objects) != len(skill.params):
        raise InvalidInputError(
            f"objects of a {skill.name!r} step", tuple(objects), f"{len(skill.params)} objects {skill.params}"
        )
    return dict(zip(skill.params, objects, strict=True))


def step_skills(domain: Any, library: Iterable[Skill], action: Any, use_symbols: bool) -> list[Skill]:
    """The library skills that can carry out a grounded action (``candidate_labels`` of the domain, in the
    operator's order): with ``use_symbols`` the operator's demos whose grasp constraint lies in the
    action's grasp symbol -- its last symbol parameter --, else every demo of the operator."""
    grasp_only = dataclasses.replace(action, symbols=tuple(action.symbols[-1:]))
    labels = candidate_labels(domain, grasp_only, use_symbols=use_symbols)
    by_label = {s.label: s for s in library}
    return [by_label[lb] for lb in labels if lb in by_label]


def scene_pair(pair: tuple[str, str], bindings: Mapping[str, str]) -> tuple[str, str]:
    """A skill constraint's demo pair renamed to scene objects (``gripper`` stays)."""
    return tuple(p if p == GRIPPER else bindings[p] for p in pair)  # type: ignore[return-value]


class ConstraintIndex:
    """Nearest-neighbour index over the candidates' pre-constraint features for one scene pair.

    ``query(z, k)`` returns candidate indices and distances, nearest first. Candidates whose pre
    constraint of that pair is missing or of another category are not in the index.
    """

    def __init__(self, features: np.ndarray, ids: Sequence[int]):
        from scipy.spatial import cKDTree

        self.ids = np.asarray(ids, dtype=int)
        self.tree = cKDTree(np.asarray(features, dtype=float)) if len(self.ids) else None

    def query(self, z: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        if self.tree is None or k <= 0:
            return np.zeros(0, dtype=int), np.zeros(0)
        k = min(k, len(self.ids))
        d, i = self.tree.query(np.asarray(z, dtype=float), k=k)
        d, i = np.atleast_1d(d), np.atleast_1d(i)
        return self.ids[i], d


class StepStream:
    """Candidates of one skeleton step, ordered lazily by cost given an accumulated constraint state.

    Args:
        skills: the demo skills that implement the step (already filtered by operator and symbol).
        objects: the step's scene objects, in the skills' parameter order.
    """

    def __init__(self, skills: Sequence[Skill], objects: Sequence[str]):
        if not skills:
            raise InvalidInputError("candidate skills", "none", "at least one demo skill for the step")
        self.skills = tuple(skills)
        self.objects = tuple(objects)
        self.bindings = [bind_skill(s, self.objects) for s in self.skills]
        # One index per (scene pair, NDF category, feature size) the candidates' pre constraints use.
        groups: dict[tuple, list[tuple[int, np.ndarray]]] = {}
        for i, (s, b) in enumerate(zip(self.skills, self.bindings, strict=True)):
            for c in s.pre:
                groups.setdefault((scene_pair(c.pair, b), c.category, c.z.shape), []).append((i, c.z))
        self._index = {
            key: ConstraintIndex(np.stack([z for _, z in members]), [i for i, _ in members])
            for key, members in groups.items()
        }

    def cost(self, i: int, state: ConstraintState) -> float:
        """Feature distance of candidate ``i``'s pre constraints to the accumulated ones."""
        total = 0.0
        for c in self.skills[i].pre:
            acc = state.get(scene_pair(c.pair, self.bindings[i]))
            if acc is not None:
                total += acc.distance(c)
        return total

    def candidates(self, state: ConstraintState) -> Iterator[Candidate]:
        """Every candidate once, cheapest first (ties keep library order).

        With a single indexed pre constraint (the usual case: an object-object step's grasp) the order
        comes from the nearest-neighbour index, queried with growing k; otherwise all are scored.
        """
        relevant = [
            (key, idx) for key, idx in self._index.items() if key[0] in state and state[key[0]].category == key[1]
        ]
        n = len(self.skills)
        if len(relevant) == 1 and len(relevant[0][1].ids) == n:
            (pair, _, _), idx = relevant[0]
            seen: set[int] = set()
            k = 4
            while len(seen) < n:
                ids, _ = idx.query(state[pair].z, k)
                for i in ids:
                    if int(i) not in seen:
                        seen.add(int(i))
                        yield Candidate(self.skills[i], self.bindings[i], self.cost(int(i), state))
                if k >= n:
                    break
                k *= 4
            return
        scored = sorted(range(n), key=lambda i: (self.cost(i, state), i))
        for i in scored:
            yield Candidate(self.skills[i], self.bindings[i], self.cost(i, state))

    def apply(self, cand: Candidate, state: ConstraintState) -> dict[tuple[str, str], Constraint]:
        """The constraint state after ``cand``: its removes deleted, its effects added (scene pairs)."""
        out = dict(state)
        for pair in cand.skill.removes:
            out.pop(scene_pair(pair, cand.bindings), None)
        for c in cand.skill.eff:
            out[scene_pair(c.pair, cand.bindings)] = c
        return out
