"""Relaxed reachability: which atoms a problem can reach ignoring delete effects, and why a goal cannot.

``relaxed_reachability(domain, problem, blocked)`` grounds the operators of the unified-planning domain
over the problem's objects and fires them until nothing new is added (delete relaxation; negated
non-static conditions count as true, static ones -- the ``blocked-*`` facts among them -- are exact).
For each goal atom it cannot reach it says why: no operator adds that relation for these categories, or
the operators that could add it need preconditions that are never reached, or are blocked.
``explain_unreachable`` is that as a message, the one ``NoSkeletonError`` carries; it is computed here,
not from a planner's output.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from nodtamp.errors import InvalidInputError
from nodtamp.planning.domain import HOLDING, SymbolicDomain
from nodtamp.planning.problem import Atom, Problem
from nodtamp.planning.up import UPDomain

if TYPE_CHECKING:  # pragma: no cover
    from nodtamp.planning.ground_action import GroundAction

__all__ = ["Reachability", "explain_unreachable", "format_atom", "relaxed_reachability", "unreachable_message"]


def format_atom(atom: Sequence[str]) -> str:
    """``(in mug_0 bin)``."""
    return "(" + " ".join(atom) + ")"


@dataclass(frozen=True)
class Reachability:
    """Result of the relaxed check: ``reached`` atoms, ``unreachable`` goal atoms and a ``reasons`` line
    for each (which operator could add it and which of its preconditions is never reached)."""

    reached: frozenset[Atom]
    unreachable: tuple[Atom, ...]
    reasons: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.unreachable


class _Grounder:
    """Ground operators of a UP domain over a problem's objects and evaluate conditions relaxed."""

    def __init__(self, up: UPDomain, objects: Mapping[str, str], blocked: set[Atom]):
        self.up = up
        self.dom = up.domain
        self.objects = dict(objects)
        for s in self.dom.grasp_symbols():
            self.objects[s.name] = str(s.pddl_type)
        self.blocked = blocked
        # Static predicates: never added or deleted by an action (their negations are evaluated exactly).
        changed = set()
        for a in up.actions.values():
            for e in a.effects:
                changed.add(e.fluent.fluent().name)
        self.static = {n for n, _ in self.dom.predicates if n not in changed}

    def of_type(self, t: str) -> list[str]:
        return [o for o, ot in self.objects.items() if self.dom.is_subtype(ot, t)]

    def ground(self) -> list[tuple[str, tuple[str, ...]]]:
        out = []
        for op in self.dom.operators:
            domains = [self.of_type(t) for _, t in op.parameters]
            for args in itertools.product(*domains):
                out.append((op.name, tuple(args)))
        return out

    def holds(self, node: Any, binding: Mapping[str, str], state: set[Atom], static_facts: set[Atom]) -> bool:
        """Relaxed truth of a UP condition (positive atoms: in ``state``; negations: exact for static
        predicates, otherwise true)."""
        if node.is_bool_constant():
            return bool(node.bool_constant_value())
        if node.is_and():
            return all(self.holds(a, binding, state, static_facts) for a in node.args)
        if node.is_or():
            return any(self.holds(a, binding, state, static_facts) for a in node.args)
        if node.is_not():
            inner = node.arg(0)
            if inner.is_fluent_exp() and inner.fluent().name in self.static:
                return self._atom(inner, binding) not in static_facts
            if inner.is_equals():
                return not self.holds(inner, binding, state, static_facts)
            return True
        if node.is_implies():
            return True
        if node.is_exists() or node.is_forall():
            vs = node.variables()
            choices = [self.of_type(v.type.name) for v in vs]
            results = (
                self.holds(
                    node.arg(0), {**binding, **{v.name: c for v, c in zip(vs, combo, strict=True)}}, state, static_facts
                )
                for combo in itertools.product(*choices)
            )
            return any(results) if node.is_exists() else all(results)
        if node.is_equals():
            a, b = (self._term(x, binding) for x in node.args)
            return a == b
        if node.is_fluent_exp():
            atom = self._atom(node, binding)
            return atom in (static_facts if node.fluent().name in self.static else state)
        return True  # anything else: optimistic

    def _term(self, x: Any, binding: Mapping[str, str]) -> str:
        if x.is_object_exp():
            return x.object().name
        if x.is_parameter_exp():
            return binding[x.parameter().name]
        if x.is_variable_exp():
            return binding[x.variable().name]
        raise InvalidInputError("condition term", str(x), "an object, parameter or variable")

    def _atom(self, node: Any, binding: Mapping[str, str]) -> Atom:
        return (node.fluent().name, *(self._term(a, binding) for a in node.args))

    def binding(self, op_name: str, args: tuple[str, ...]) -> dict[str, str]:
        a = self.up.actions[op_name]
        return {p.name: v for p, v in zip(a.parameters, args, strict=True)}

    def add_effects(self, op_name: str, args: tuple[str, ...]) -> list[Atom]:
        b = self.binding(op_name, args)
        return [self._atom(e.fluent, b) for e in self.up.actions[op_name].effects if e.value.is_true()]


def _goal_matches(goal: Atom, atom: Atom) -> bool:
    """A stored goal atom (trailing grasp args may be omitted) matches a ground atom."""
    return atom[: len(goal)] == goal


def relaxed_reachability(
    domain: SymbolicDomain, problem: Problem, blocked: Sequence[GroundAction] = (), up: UPDomain | None = None
) -> Reachability:
    """Which atoms are reachable ignoring delete effects (and counting negated non-static conditions as
    true), and for each unreachable goal atom why: no operator adds it for these categories, or the
    operators that could add it have preconditions that are never reached (or are blocked)."""
    up = up or UPDomain(domain)
    blocked_atoms = {b.blocked_atom for b in blocked}
    g = _Grounder(up, problem.objects, blocked_atoms)
    static_facts = {a for a in problem.init if a[0] in g.static} | blocked_atoms
    state = {a for a in problem.init if a[0] not in g.static}
    pending = g.ground()
    while True:
        fired = []
        for op_name, args in pending:
            pre = up.actions[op_name].preconditions
            b = g.binding(op_name, args)
            if all(g.holds(c, b, state, static_facts) for c in pre):
                fired.append((op_name, args))
        if not fired:
            break
        new = set()
        for op_name, args in fired:
            new.update(g.add_effects(op_name, args))
        pending = [x for x in pending if x not in set(fired)]
        if new <= state:
            break
        state |= new
    reached = frozenset(state | static_facts)
    unreachable = tuple(a for a in problem.goal if not any(_goal_matches(a, r) for r in reached))
    reasons = tuple(_why(a, domain, problem, g, state, static_facts, up) for a in unreachable)
    return Reachability(reached, unreachable, reasons)


def _why(
    goal: Atom,
    domain: SymbolicDomain,
    problem: Problem,
    g: _Grounder,
    state: set[Atom],
    static_facts: set[Atom],
    up: UPDomain,
) -> str:
    rel, *args = goal
    cats = tuple(g.objects.get(a, "?") for a in args)
    adders = [op for op in domain.operators if op.relation == rel]

    def added_types(op: Any) -> tuple[str, ...]:  # argument types of the atom the operator adds
        return (op.categories[0], op.grasp_type) if op.relation == HOLDING else op.categories

    fitting = [
        op
        for op in adders
        if len(added_types(op)) >= len(args)
        and all(domain.is_subtype(c, t) for c, t in zip(cats, added_types(op), strict=False))
    ]
    head = f"goal {format_atom(goal)}"
    if not adders:
        by = sorted({op.relation for op in domain.operators})
        return f"{head}: no operator adds {rel!r} (operators add: {', '.join(by)})"
    if not fitting:
        have = ", ".join(f"{op.name} ({', '.join(op.categories)})" for op in adders)
        return f"{head}: no operator adds {rel!r} for ({', '.join(cats)}); {rel!r} is added by: {have}"
    # Operators that could add it: which preconditions fail for the grounded instances with these objects.
    parts = []
    for op in fitting:
        for op_name, a in g.ground():
            if op_name != op.name or a[: len(args)] != tuple(args):
                continue
            b = g.binding(op_name, a)
            failing = [c for c in up.actions[op_name].preconditions if not g.holds(c, b, state, static_facts)]
            call = format_atom((op_name, *a))
            if any(
                c.is_not() and c.arg(0).is_fluent_exp() and c.arg(0).fluent().name.startswith("blocked-")
                for c in failing
            ):
                parts.append(f"{call} is blocked")
            elif any(c.is_equals() or c.is_or() and all(x.is_equals() for x in c.args) for c in failing):
                continue  # a grasp symbol this operator's demos do not use
            else:
                parts.append(
                    f"{call} needs {' and '.join(_node_pddl(c, b) for c in failing)}, never reached"
                    + _achievers_note(failing, b, g)
                )
    detail = "; ".join(parts) if parts else "no grounding of " + ", ".join(op.name for op in fitting) + " applies"
    return f"{head} is unreachable: {detail}"


def _achievers_note(failing: Sequence[Any], binding: Mapping[str, str], g: _Grounder) -> str:
    """For failed atoms whose every achiever is blocked, say so (``(pick-mug mug_0 g_mug_0) is blocked``)."""
    notes = []
    for c in failing:
        if not c.is_fluent_exp():
            continue
        atom = g._atom(c, binding)
        achievers = [(n, a) for n, a in g.ground() if atom in g.add_effects(n, a)]
        blocked = [(n, a) for n, a in achievers if (f"blocked-{n}", *a) in g.blocked]
        if achievers and len(blocked) == len(achievers):
            by = ", ".join(format_atom((n, *a)) for n, a in blocked)
            notes.append(f"{format_atom(atom)} is added only by {by} (blocked)")
        elif not achievers:
            notes.append(f"no operator adds {format_atom(atom)}")
    return f" ({'; '.join(notes)})" if notes else ""


def _node_pddl(node: Any, binding: Mapping[str, str]) -> str:
    """A condition as PDDL text with parameters replaced by their objects."""
    if node.is_fluent_exp():
        return format_atom((node.fluent().name, *(_term_pddl(a, binding) for a in node.args)))
    if node.is_not():
        return f"(not {_node_pddl(node.arg(0), binding)})"
    if node.is_and() or node.is_or():
        return "(" + ("and " if node.is_and() else "or ") + " ".join(_node_pddl(a, binding) for a in node.args) + ")"
    if node.is_exists() or node.is_forall():
        vs = " ".join(f"?{v.name} - {v.type.name}" for v in node.variables())
        quantifier = "exists" if node.is_exists() else "forall"
        return f"({quantifier} ({vs}) {_node_pddl(node.arg(0), binding)})"
    if node.is_equals():
        return "(= " + " ".join(_term_pddl(a, binding) for a in node.args) + ")"
    return str(node)


def _term_pddl(x: Any, binding: Mapping[str, str]) -> str:
    if x.is_object_exp():
        return x.object().name
    if x.is_parameter_exp():
        return binding.get(x.parameter().name, "?" + x.parameter().name)
    if x.is_variable_exp():
        return binding.get(x.variable().name, "?" + x.variable().name)
    return str(x)


def explain_unreachable(domain: SymbolicDomain, problem: Problem, blocked: Sequence[GroundAction] = ()) -> str | None:
    """A message naming the goal atoms the relaxed check cannot reach and why; None if all are reachable."""
    r = relaxed_reachability(domain, problem, blocked)
    return None if r.ok else unreachable_message(problem, r)


def unreachable_message(problem: Problem, r: Reachability) -> str:
    atoms = " ".join(format_atom(a) for a in r.unreachable)
    return f"no skeleton for problem {problem.name!r}: goal {atoms} cannot be reached\n  " + "\n  ".join(r.reasons)
