"""The emitted symbolic domain: :class:`SymbolicDomain` (types, constraint symbols, operators, predicates).

A ``SymbolicDomain`` is what emission (``nodtamp.planning.emit``, which also says how symbols and
operators are made) builds from a skill library and the domain's hand-written ``symbolic.json``
(``nodtamp.planning.domain_spec``). ``write_domain`` (in ``emit``) writes ``domain.pddl``
(unified-planning's ``PDDLWriter``, via ``nodtamp.planning.up``) and ``domain.json`` (the symbols'
members and the operators' demos, which PDDL cannot hold) beside it; ``load_domain`` reads them back
without building the skill library. Lookups here (``operator``, ``symbol_of``, ``candidates``,
``candidate_labels``) are what the skeleton generator and the streams use; nothing here imports
unified-planning or the skill library.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.planning.domain_spec import SPEC_FILE, DomainSpec
from nodtamp.skills.modes import GRIPPER, HAND_OBJECT, OBJECT_OBJECT

__all__ = [
    "DOMAIN_FORMAT_VERSION",
    "HAND_EMPTY",
    "HOLDING",
    "JSON_FILE",
    "PDDL_FILE",
    "ROLE_VARS",
    "ConstraintSymbol",
    "Member",
    "Operator",
    "SymbolicDomain",
    "candidate_labels",
    "load_domain",
]

DOMAIN_FORMAT_VERSION = 1
HOLDING = "holding"
HAND_EMPTY = "handempty"
PDDL_FILE = "domain.pddl"
JSON_FILE = "domain.json"
ROLE_VARS = {HAND_OBJECT: ("obj",), OBJECT_OBJECT: ("held", "target")}

Member = tuple[str, str, int]
"""A constraint of the library: (skill label, ``"pre"`` | ``"eff"``, index into that tuple)."""


# ================================================================================================ symbols


@dataclass(frozen=True)
class ConstraintSymbol:
    """A cluster of comparable demo constraints, one symbol of the PDDL domain.

    name: ``g_mug_0``; pair: the pair kind by categories (``("gripper", "mug")``); category: the NDF
    category of the features; members: (skill label, "pre"|"eff", index) of each constraint;
    pddl_type: the PDDL type of grasp symbols (``mug-grasp``; they are domain constants), None for
    relation symbols (not in the PDDL).
    """

    name: str
    pair: tuple[str, str]
    category: str
    members: tuple[Member, ...]
    pddl_type: str | None = None

    @property
    def is_grasp(self) -> bool:
        return self.pair[0] == GRIPPER


# ================================================================================================ operators


@dataclass(frozen=True)
class Operator:
    """One PDDL operator: a skill type over a category signature.

    name: ``insert-mug-cabinet``; skill: skill type (``insert``); mode: hand-object / object-object;
    relation: the predicate it adds (``holding``, ``in``, ``on``); categories: the object parameters'
    categories, in skill-param order (``("mug", "cabinet")``); parameters: PDDL (name, type) of every
    parameter, objects first, the grasp symbol last; labels: the demo skills implementing it;
    grasp_symbols: the grasp symbols its demos use (a pick's eff, an object-object skill's pre), what
    ``?g`` may be; eff_symbols: the symbols of its demos' eff constraints (relation symbols for
    object-object operators); conditions: the extra hand-written preconditions (PDDL text).
    """

    name: str
    skill: str
    mode: str
    relation: str
    categories: tuple[str, ...]
    parameters: tuple[tuple[str, str], ...]
    labels: tuple[str, ...]
    grasp_symbols: tuple[str, ...]
    eff_symbols: tuple[str, ...] = ()
    conditions: tuple[str, ...] = ()

    @property
    def roles(self) -> tuple[str, ...]:
        """``("obj",)`` or ``("held", "target")``: the object parameters' roles."""
        return ROLE_VARS[self.mode]

    @property
    def grasp_type(self) -> str:
        return self.parameters[-1][1]

    @property
    def blocked_predicate(self) -> str:
        return f"blocked-{self.name}"


@dataclass(frozen=True)
class SymbolicDomain:
    """The symbolic domain emitted from a skill library (see the module docstring).

    name: PDDL domain name; directory: the domain folder; threshold: the symbol clustering threshold;
    types: (type, parent) in declaration order (parent ``object`` for the top types); categories: the
    object categories (PDDL types under ``supertype``); symbols; operators; predicates:
    (name, ((param, type), ...)) of every predicate, the ``blocked-*`` ones included; spec: the hand-written
    part it came from.
    """

    name: str
    directory: str
    threshold: float
    supertype: str
    types: tuple[tuple[str, str], ...]
    categories: tuple[str, ...]
    symbols: tuple[ConstraintSymbol, ...]
    operators: tuple[Operator, ...]
    predicates: tuple[tuple[str, tuple[tuple[str, str], ...]], ...]
    spec: DomainSpec

    # ------------------------------------------------------------------------------------------ lookups

    def operator(self, name: str) -> Operator:
        for op in self.operators:
            if op.name == name:
                return op
        raise UnknownNameError("operator", name, [o.name for o in self.operators])

    def symbol(self, name: str) -> ConstraintSymbol:
        for s in self.symbols:
            if s.name == name:
                return s
        raise UnknownNameError("constraint symbol", name, [s.name for s in self.symbols])

    def symbol_of(self, label: str, kind: str, index: int = 0) -> str:
        """The symbol a library constraint (skill label, ``"pre"``/``"eff"``, index) fell in."""
        for s in self.symbols:
            if (label, kind, index) in s.members:
                return s.name
        raise UnknownNameError(
            "constraint",
            f"{label}.{kind}[{index}]",
            [f"{m[0]}.{m[1]}[{m[2]}]" for s in self.symbols for m in s.members],
        )

    def grasp_symbols(self, category: str | None = None) -> tuple[ConstraintSymbol, ...]:
        """Grasp symbols (domain constants), optionally of one object category."""
        return tuple(s for s in self.symbols if s.is_grasp and (category is None or s.pair[1] == category))

    def candidates(self, operator: str, symbol: str) -> tuple[str, ...]:
        """Skill labels implementing ``operator`` whose grasp constraint (a pick's eff, an object-object
        skill's pre) lies in ``symbol``: the demos a grounded action may bind to."""
        op = self.operator(operator)
        members = {m[0] for m in self.symbol(symbol).members if m[1] == ("eff" if op.mode == HAND_OBJECT else "pre")}
        return tuple(lab for lab in op.labels if lab in members)

    def predicate(self, name: str) -> tuple[tuple[str, str], ...]:
        for n, sig in self.predicates:
            if n == name:
                return sig
        raise UnknownNameError("predicate", name, [n for n, _ in self.predicates])

    def parent(self, type_name: str) -> str | None:
        for t, p in self.types:
            if t == type_name:
                return p
        return None

    def is_subtype(self, t: str, of: str) -> bool:
        """``t`` is ``of`` or below it (every type is below PDDL's ``object``)."""
        seen = 0
        cur: str | None = t
        while cur is not None and seen < 64:
            if cur == of:
                return True
            cur = self.parent(cur)
            seen += 1
        return of == "object"

    @property
    def type_names(self) -> tuple[str, ...]:
        return tuple(t for t, _ in self.types)

    # ------------------------------------------------------------------------------------------ io

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": DOMAIN_FORMAT_VERSION,
            "generated_by": "nodtamp emit-domain (do not edit; edit symbolic.json and the demos)",
            "name": self.name,
            "threshold": self.threshold,
            "supertype": self.supertype,
            "types": [list(t) for t in self.types],
            "categories": list(self.categories),
            "symbols": [
                {
                    "name": s.name,
                    "pair": list(s.pair),
                    "category": s.category,
                    "pddl_type": s.pddl_type,
                    "members": [list(m) for m in s.members],
                }
                for s in self.symbols
            ],
            "operators": [
                {
                    "name": o.name,
                    "skill": o.skill,
                    "mode": o.mode,
                    "relation": o.relation,
                    "categories": list(o.categories),
                    "parameters": [list(p) for p in o.parameters],
                    "labels": list(o.labels),
                    "grasp_symbols": list(o.grasp_symbols),
                    "eff_symbols": list(o.eff_symbols),
                    "conditions": list(o.conditions),
                }
                for o in self.operators
            ],
            "predicates": [[n, [list(p) for p in sig]] for n, sig in self.predicates],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], directory: str, spec: DomainSpec) -> SymbolicDomain:
        if d.get("format_version") != DOMAIN_FORMAT_VERSION:
            raise InvalidInputError(
                "domain.json format_version",
                d.get("format_version"),
                f"{DOMAIN_FORMAT_VERSION} (regenerate with `nodtamp emit-domain`)",
            )
        return cls(
            name=d["name"],
            directory=directory,
            threshold=float(d["threshold"]),
            supertype=d["supertype"],
            types=tuple((t, p) for t, p in d["types"]),
            categories=tuple(d["categories"]),
            symbols=tuple(
                ConstraintSymbol(
                    s["name"],
                    tuple(s["pair"]),
                    s["category"],
                    tuple((m[0], m[1], int(m[2])) for m in s["members"]),
                    s["pddl_type"],
                )
                for s in d["symbols"]
            ),
            operators=tuple(
                Operator(
                    o["name"],
                    o["skill"],
                    o["mode"],
                    o["relation"],
                    tuple(o["categories"]),
                    tuple((a, b) for a, b in o["parameters"]),
                    tuple(o["labels"]),
                    tuple(o["grasp_symbols"]),
                    tuple(o["eff_symbols"]),
                    tuple(o["conditions"]),
                )
                for o in d["operators"]
            ),
            predicates=tuple((n, tuple((a, b) for a, b in sig)) for n, sig in d["predicates"]),
            spec=spec,
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1) + "\n"


def candidate_labels(domain: SymbolicDomain, action: Any, use_symbols: bool = True) -> tuple[str, ...]:
    """The skill labels (demos) that may carry out a grounded action (anything with ``operator`` and
    ``symbols``, e.g. a ``GroundAction``): with ``use_symbols`` only those whose grasp constraint lies in
    one of the action's symbols, otherwise every demo of its operator (the ablation without symbols)."""
    op = domain.operator(action.operator)
    if not use_symbols or not action.symbols:
        return op.labels
    out: list[str] = []
    for sym in action.symbols:
        out += [lab for lab in domain.candidates(op.name, sym) if lab not in out]
    return tuple(lab for lab in op.labels if lab in out)


def load_domain(domain_dir: str | os.PathLike[str]) -> SymbolicDomain:
    """The emitted domain of a folder, read from its ``domain.json`` (no skill library needed)."""
    d = Path(domain_dir)
    js = d / JSON_FILE
    if not js.exists():
        raise InvalidInputError("domain", f"{js} missing", f"an emitted domain (run `nodtamp emit-domain {d}`)")
    spec = DomainSpec.load(d / SPEC_FILE)
    return SymbolicDomain.from_dict(json.loads(js.read_text()), str(d), spec)
