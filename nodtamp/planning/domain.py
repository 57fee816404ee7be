"""PDDL emission: a ``SkillLibrary`` + the domain's hand-written ``symbolic.json`` -> ``SymbolicDomain``.

Constraint symbols
    The library's constraints are grouped by what makes them comparable: the pair kind by categories
    (``("gripper", "mug")`` for grasps, ``("mug", "cabinet")`` for relations), the NDF category their
    feature lives in and the feature size. Each group is clustered by complete-linkage agglomeration on
    ``Constraint.distance`` and cut at ``threshold``: every two constraints of one symbol are at most
    ``threshold`` apart. Symbols are numbered per group in library order (demo-file order):
    ``g_<category>_<i>`` for grasps (gripper pairs), ``r_<held>_<target>_<i>`` for relations.

    Default threshold ``DEFAULT_SYMBOL_THRESHOLD`` = 0.6 (descriptor distances lie in [0, 2]). Measured on
    the shipped tabletop library (mug NDF): the handle pick's eff and the cabinet insert's pre are 0.000
    apart (the insert's grasp feature is the pick's last pose), likewise rim pick / bin place; handle vs
    rim grasps are 1.311 apart. Re-describing a demo grasp perturbed by demo-sized noise (5 mm, 3 deg,
    8 draws each) moves its feature 0.05-0.30 away from the original and leaves it 1.30-1.33 from the
    other grasp. 0.6 is twice the largest noise spread and under half the handle-rim gap, so repeated
    demos of one grasp share a symbol and different grasps do not.

Operators
    One per skill type and category signature: ``pick-mug(?obj_mug - mug, ?g_mug - mug-grasp)``,
    ``insert-mug-cabinet(?held_mug - mug, ?target_cabinet - cabinet, ?g_mug - mug-grasp)``. Grasp symbols
    are typed domain constants (``g_mug_0 - mug-grasp``, ``mug-grasp - grasp``); object categories are
    PDDL types under the common supertype ``item``.

    * a hand-object skill (``holding`` in ``symbolic.json``) needs ``(handempty)``, adds
      ``(holding ?obj ?g)`` and deletes ``(handempty)``;
    * an object-object skill needs ``(holding ?held ?g)``, adds its relation (``(in ?held ?target)``,
      ``(on ...)``), deletes the holding and adds ``(handempty)``.

    The grasp parameter ``?g`` is restricted to the symbols the operator's demos use (a pick's eff
    constraints, an object-object skill's pre constraints) by one disjunction of equalities,
    ``(or (= ?g g_mug_0) ...)``, left out when the demos cover every symbol of the grasp type. This keeps
    one operator per skill type and signature and lets the grounded action name its symbol.
    Every operator also has a static ``(blocked-<operator> <its parameters>)`` predicate and the
    precondition ``(not (blocked-<operator> ...))``: a skeleton generator forbids a grounded action by
    adding that fact to the problem. Extra preconditions (``symbolic.json`` ``preconditions``) are added
    to every operator they match.

``symbolic.json`` (the hand-written part of a domain, see ``domains/tabletop/README.md``) names the
relation each skill type adds and the extra preconditions; a user adding a demo of a new skill type edits
only that file. ``write_domain`` writes ``domain.pddl`` (unified-planning's ``PDDLWriter``) and
``domain.json`` (the symbols' members and the operators' demos, which PDDL cannot hold) beside it;
``load_domain`` reads them back without building the skill library. Emission is deterministic.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import OrderedDict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nodtamp.errors import InvalidInputError, PDDLError, UnknownNameError
from nodtamp.planning.sexpr import SExpr, SList, Sym, read_sexprs, typed_list

if TYPE_CHECKING:  # pragma: no cover
    from nodtamp.skills import Skill, SkillLibrary

__all__ = [
    "DEFAULT_SYMBOL_THRESHOLD",
    "DOMAIN_FORMAT_VERSION",
    "GRIPPER",
    "HAND_EMPTY",
    "HOLDING",
    "ConstraintGroup",
    "ConstraintSymbol",
    "DomainSpec",
    "ExtraPrecondition",
    "Operator",
    "SymbolicDomain",
    "UPDomain",
    "build_domain",
    "candidate_labels",
    "constraint_groups",
    "emit_domain",
    "format_distance_table",
    "load_domain",
    "write_domain",
]

DEFAULT_SYMBOL_THRESHOLD = 0.6
DOMAIN_FORMAT_VERSION = 1
SPEC_FORMAT_VERSION = 1
GRIPPER = "gripper"
HOLDING = "holding"
HAND_EMPTY = "handempty"
HAND_OBJECT = "hand-object"
OBJECT_OBJECT = "object-object"
SPEC_FILE = "symbolic.json"
PDDL_FILE = "domain.pddl"
JSON_FILE = "domain.json"
ROLE_VARS = {HAND_OBJECT: ("obj",), OBJECT_OBJECT: ("held", "target")}

Member = tuple[str, str, int]
"""A constraint of the library: (skill label, ``"pre"`` | ``"eff"``, index into that tuple)."""


# ================================================================================================ spec


@dataclass(frozen=True)
class ExtraPrecondition:
    """A hand-written precondition added to every operator it matches.

    skill: skill type (``hang``) or ``"*"``; categories: role -> category the operator must have
    (roles ``obj`` for hand-object, ``held`` / ``target`` for object-object); condition: PDDL text over
    ``?obj`` / ``?held`` / ``?target`` / ``?g`` and the domain's predicates; line: where it is in the
    spec file (for errors); reason: why (documentation only).
    """

    skill: str
    categories: tuple[tuple[str, str], ...]
    condition: str
    line: int | None = None
    reason: str = ""

    def matches(self, skill: str, roles: Mapping[str, str]) -> bool:
        if self.skill not in ("*", skill):
            return False
        return all(roles.get(r) == c for r, c in self.categories)


@dataclass(frozen=True)
class DomainSpec:
    """The hand-written symbolic part of a domain (``<domain>/symbolic.json``).

    name: PDDL domain name (the writer appends ``-domain``); supertype: the PDDL type every object
    category sits under; grasp_supertype: the type of the grasp-symbol types (``<category>-grasp``);
    relations: skill type -> predicate it adds (``holding`` for hand-object skills; a binary relation such
    as ``in`` / ``on`` for object-object ones); preconditions: extra preconditions; categories: object
    categories declared even without a demo (e.g. obstacles); path: the file it was read from.
    """

    name: str
    supertype: str = "item"
    grasp_supertype: str = "grasp"
    relations: tuple[tuple[str, str], ...] = ()
    preconditions: tuple[ExtraPrecondition, ...] = ()
    categories: tuple[str, ...] = ()
    path: str = ""

    def relation(self, skill: str) -> str:
        """The predicate a skill type adds; an unknown type names the file to edit."""
        for k, v in self.relations:
            if k == skill:
                return v
        where = self.path or SPEC_FILE
        raise UnknownNameError(
            f"skill type in {where} 'relations' (add it there)", skill, [k for k, _ in self.relations]
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DomainSpec:
        """Read and validate ``symbolic.json``."""
        p = Path(path)
        if p.is_dir():
            p = p / SPEC_FILE
        if not p.exists():
            raise InvalidInputError("domain spec", f"{p} missing", f"a {SPEC_FILE} (see domains/tabletop/README.md)")
        text = p.read_text()
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise PDDLError(str(p), e.lineno, None, f"invalid JSON: {e.msg}") from None
        return cls.from_dict(d, path=str(p), text=text)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "", text: str = "") -> DomainSpec:
        def need(key: str, kind: type) -> Any:
            if key not in d or not isinstance(d[key], kind):
                raise InvalidInputError(f"{path or 'domain spec'} key {key!r}", d.get(key), f"a {kind.__name__}")
            return d[key]

        version = d.get("format_version", SPEC_FORMAT_VERSION)
        if version != SPEC_FORMAT_VERSION:
            raise InvalidInputError(f"{path} format_version", version, str(SPEC_FORMAT_VERSION))
        relations = need("relations", dict)
        for skill, rel in relations.items():
            if not isinstance(rel, str) or not rel:
                raise InvalidInputError(f"{path} relation of {skill!r}", rel, "a predicate name")
        extras = []
        for i, e in enumerate(d.get("preconditions", [])):
            if not isinstance(e, Mapping) or not isinstance(e.get("condition"), str):
                raise InvalidInputError(f"{path} preconditions[{i}]", e, "an object with a 'condition' string")
            cats = e.get("categories", {})
            if not isinstance(cats, Mapping):
                raise InvalidInputError(f"{path} preconditions[{i}].categories", cats, "role -> category")
            bad = [r for r in cats if r not in ("obj", "held", "target")]
            if bad:
                raise UnknownNameError(
                    f"role in {path} preconditions[{i}].categories", bad[0], ["held", "obj", "target"]
                )
            extras.append(
                ExtraPrecondition(
                    skill=str(e.get("skill", "*")),
                    categories=tuple(sorted((str(k), str(v)) for k, v in cats.items())),
                    condition=e["condition"],
                    line=_line_of(text, e["condition"]),
                    reason=str(e.get("reason", "")),
                )
            )
        return cls(
            name=str(need("name", str)),
            supertype=str(d.get("supertype", "item")),
            grasp_supertype=str(d.get("grasp_supertype", "grasp")),
            relations=tuple((str(k), str(v)) for k, v in relations.items()),
            preconditions=tuple(extras),
            categories=tuple(str(c) for c in d.get("categories", [])),
            path=path,
        )


def _line_of(text: str, snippet: str) -> int | None:
    """1-based line of a JSON string value in ``text`` (its first occurrence), None if not found."""
    needle = json.dumps(snippet)
    i = text.find(needle)
    return None if i < 0 else text.count("\n", 0, i) + 1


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


@dataclass(frozen=True)
class ConstraintGroup:
    """Comparable constraints (same pair kind, NDF category and feature size) and their distances.

    members: (label, kind, index) in library order; distances: (n, n) ``Constraint.distance``; labels:
    the symbol each member fell in (same order).
    """

    pair: tuple[str, str]
    category: str
    members: tuple[Member, ...]
    distances: np.ndarray = field(repr=False)
    symbols: tuple[str, ...] = ()


def _member_constraints(library: Iterable[Skill]) -> list[tuple[Skill, str, int, Any]]:
    out = []
    for s in library:
        for kind in ("pre", "eff"):
            for i, c in enumerate(getattr(s, kind)):
                out.append((s, kind, i, c))
    return out


def _pair_kind(skill: Skill, pair: tuple[str, str]) -> tuple[str, str]:
    a, b = pair
    return (GRIPPER if a == GRIPPER else skill.categories[a], skill.categories[b])


def _symbol_prefix(pair: tuple[str, str]) -> str:
    return f"g_{pair[1]}" if pair[0] == GRIPPER else f"r_{pair[0]}_{pair[1]}"


def _complete_linkage(D: np.ndarray, threshold: float) -> list[int]:
    """Cluster ids (numbered by first member) of complete-linkage clusters cut at ``threshold``."""
    n = len(D)
    if n == 1:
        return [0]
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    Z = linkage(squareform(D, checks=False), method="complete")
    raw = fcluster(Z, t=threshold, criterion="distance")
    first: dict[int, int] = {}
    for r in raw:
        first.setdefault(int(r), len(first))
    return [first[int(r)] for r in raw]


def constraint_groups(
    library: Iterable[Skill], threshold: float = DEFAULT_SYMBOL_THRESHOLD
) -> tuple[ConstraintGroup, ...]:
    """The library's comparable constraint groups with distance matrices and symbol assignment."""
    if not (threshold >= 0.0):
        raise InvalidInputError("threshold", threshold, "a distance >= 0 (descriptor distances lie in [0, 2])")
    groups: dict[tuple[Any, ...], list[tuple[Member, Any]]] = {}
    for s, kind, i, c in _member_constraints(library):
        key = (_pair_kind(s, c.pair), c.category, tuple(np.shape(c.z)))
        groups.setdefault(key, []).append(((s.label, kind, i), c))
    out = []
    for (pair, category, _shape), items in groups.items():
        cs = [c for _, c in items]
        D = np.array([[a.distance(b) for b in cs] for a in cs], dtype=float)
        ids = _complete_linkage(D, threshold)
        prefix = _symbol_prefix(pair)
        out.append(ConstraintGroup(pair, category, tuple(m for m, _ in items), D, tuple(f"{prefix}_{k}" for k in ids)))
    return tuple(out)


def format_distance_table(group: ConstraintGroup, digits: int = 3) -> str:
    """The group's distance matrix as text (rows: ``label.kind[i] -> symbol``)."""
    names = [f"{lab}.{kind}[{i}]" for lab, kind, i in group.members]
    width = max(len(n) for n in names)
    head = f"{group.pair[0]}-{group.pair[1]} constraints ({group.category} NDF), distance matrix:"
    cols = "  ".join(f"{j:>6d}" for j in range(len(names)))
    lines = [head, f"{'':>{width + 4}}  {'':<12} {cols}"]
    for j, (n, sym) in enumerate(zip(names, group.symbols, strict=True)):
        row = "  ".join(f"{v:6.{digits}f}" for v in group.distances[j])
        lines.append(f"{j:>2d}  {n:<{width}}  -> {sym:<10} {row}")
    return "\n".join(lines)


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

    def to_up(self, env: Any = None) -> UPDomain:
        """The domain as unified-planning objects (in a fresh ``Environment`` unless ``env`` is given)."""
        return UPDomain(self, env)

    def to_pddl(self) -> str:
        """``domain.pddl`` text (unified-planning ``PDDLWriter``, constants in symbol order)."""
        return self.to_up().domain_pddl()


# ================================================================================================ emission


def emit_domain(
    library: SkillLibrary | Sequence[Skill],
    spec: DomainSpec,
    *,
    threshold: float = DEFAULT_SYMBOL_THRESHOLD,
    directory: str | os.PathLike[str] = "",
) -> SymbolicDomain:
    """Cluster the library's constraints into symbols and build one operator per skill type and
    category signature (see the module docstring)."""
    skills = list(library)
    if not skills:
        raise InvalidInputError("library", "no skills", "a skill library with at least one demo")
    groups = constraint_groups(skills, threshold)
    sym_of: dict[Member, str] = {}
    symbols: list[ConstraintSymbol] = []
    for g in groups:
        names = list(dict.fromkeys(g.symbols))
        for name in names:
            members = tuple(m for m, s in zip(g.members, g.symbols, strict=True) if s == name)
            pddl_type = f"{g.pair[1]}-{spec.grasp_supertype}" if g.pair[0] == GRIPPER else None
            symbols.append(ConstraintSymbol(name, g.pair, g.category, members, pddl_type))
            for m in members:
                sym_of[m] = name

    # Categories: every object category a skill touches, in library order, then the spec's extras.
    categories = list(
        dict.fromkeys([c for s in skills for c in (s.categories[p] for p in s.params)] + list(spec.categories))
    )
    grasp_types = list(dict.fromkeys(s.pddl_type for s in symbols if s.pddl_type))
    reserved = {spec.supertype, spec.grasp_supertype, "object"}
    clash = [c for c in categories if c in reserved or c in grasp_types]
    if clash:
        raise InvalidInputError("object category", clash[0], f"a name other than {sorted(reserved | set(grasp_types))}")
    types = (
        [(spec.supertype, "object"), (spec.grasp_supertype, "object")]
        + [(t, spec.grasp_supertype) for t in grasp_types]
        + [(c, spec.supertype) for c in categories]
    )

    # Operators: group skills by (type, mode, category signature), in library order.
    by_sig: dict[tuple[str, str, tuple[str, ...]], list[Skill]] = {}
    for s in skills:
        sig = tuple(s.categories[p] for p in s.params)
        if len(sig) != len(ROLE_VARS.get(s.mode, ())):
            raise InvalidInputError(
                f"skill {s.label!r}",
                f"{s.mode} with params {s.params}",
                "hand-object with 1 object or object-object with 2",
            )
        by_sig.setdefault((s.name, s.mode, sig), []).append(s)
    relations_used: list[str] = []
    operators = []
    for (skill_type, mode, sig), members in by_sig.items():
        relation = spec.relation(skill_type)
        if mode == HAND_OBJECT and relation != HOLDING:
            raise InvalidInputError(
                f"relation of hand-object skill type {skill_type!r} in {spec.path or SPEC_FILE}",
                relation,
                f"{HOLDING!r}",
            )
        if mode == OBJECT_OBJECT and relation == HOLDING:
            raise InvalidInputError(
                f"relation of object-object skill type {skill_type!r} in {spec.path or SPEC_FILE}",
                relation,
                "a binary relation other than 'holding' (e.g. 'in', 'on')",
            )
        grasp_cat = sig[0]
        grasp_kind = "eff" if mode == HAND_OBJECT else "pre"
        grasp_syms = []
        eff_syms = []
        for s in members:
            for i, c in enumerate(getattr(s, grasp_kind)):
                if c.pair[0] == GRIPPER:
                    grasp_syms.append(sym_of[(s.label, grasp_kind, i)])
            for i, _ in enumerate(s.eff):
                eff_syms.append(sym_of[(s.label, "eff", i)])
        grasp_syms = list(dict.fromkeys(grasp_syms))
        if not grasp_syms:
            raise InvalidInputError(
                f"skill type {skill_type!r} over {sig}",
                "no gripper constraint",
                "a pick's eff or an object-object skill's pre with a (gripper, object) pair",
            )
        roles = ROLE_VARS[mode]
        params = tuple((f"{r}_{c}", c) for r, c in zip(roles, sig, strict=True))
        params += ((f"g_{grasp_cat}", f"{grasp_cat}-{spec.grasp_supertype}"),)
        role_cats = dict(zip(roles, sig, strict=True))
        conds = tuple(e.condition for e in spec.preconditions if e.matches(skill_type, role_cats))
        operators.append(
            Operator(
                name="-".join((skill_type, *sig)),
                skill=skill_type,
                mode=mode,
                relation=relation,
                categories=sig,
                parameters=params,
                labels=tuple(s.label for s in members),
                grasp_symbols=tuple(grasp_syms),
                eff_symbols=tuple(dict.fromkeys(eff_syms)),
                conditions=conds,
            )
        )
        if relation != HOLDING:
            relations_used.append(relation)
    names = [o.name for o in operators]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InvalidInputError("operator name", dup, "one operator per skill type and category signature")

    predicates: list[tuple[str, tuple[tuple[str, str], ...]]] = [
        (HAND_EMPTY, ()),
        (HOLDING, (("o", spec.supertype), ("g", spec.grasp_supertype))),
    ]
    for rel in dict.fromkeys(relations_used):
        predicates.append((rel, (("o", spec.supertype), ("t", spec.supertype))))
    for op in operators:
        predicates.append((op.blocked_predicate, op.parameters))
    domain = SymbolicDomain(
        name=spec.name,
        directory=str(directory),
        threshold=float(threshold),
        supertype=spec.supertype,
        types=tuple(types),
        categories=tuple(categories),
        symbols=tuple(symbols),
        operators=tuple(operators),
        predicates=tuple(predicates),
        spec=spec,
    )
    domain.to_up()  # validates the hand-written conditions (PDDLError with the spec's file and line)
    return domain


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


def build_domain(
    domain_dir: str | os.PathLike[str],
    *,
    library: SkillLibrary | None = None,
    threshold: float = DEFAULT_SYMBOL_THRESHOLD,
) -> SymbolicDomain:
    """``emit_domain`` for a domain folder: its ``symbolic.json`` and (unless given) the skill library of
    its demos (``SkillLibrary.from_domain``, features cached)."""
    d = Path(domain_dir)
    spec = DomainSpec.load(d / SPEC_FILE)
    if library is None:
        from nodtamp.skills import SkillLibrary

        library = SkillLibrary.from_domain(d)
    return emit_domain(library, spec, threshold=threshold, directory=str(d))


def write_domain(domain: SymbolicDomain, directory: str | os.PathLike[str] | None = None) -> tuple[Path, Path]:
    """Write ``domain.pddl`` and ``domain.json`` into ``directory`` (default: the domain's folder)."""
    d = Path(directory if directory is not None else domain.directory)
    d.mkdir(parents=True, exist_ok=True)
    pddl, js = d / PDDL_FILE, d / JSON_FILE
    pddl.write_text(domain.to_pddl())
    js.write_text(domain.to_json())
    return pddl, js


def load_domain(domain_dir: str | os.PathLike[str]) -> SymbolicDomain:
    """The emitted domain of a folder, read from its ``domain.json`` (no skill library needed)."""
    d = Path(domain_dir)
    js = d / JSON_FILE
    if not js.exists():
        raise InvalidInputError("domain", f"{js} missing", f"an emitted domain (run `nodtamp emit-domain {d}`)")
    spec = DomainSpec.load(d / SPEC_FILE)
    return SymbolicDomain.from_dict(json.loads(js.read_text()), str(d), spec)


# ================================================================================================ unified-planning


class UPDomain:
    """A ``SymbolicDomain`` as unified-planning objects, in its own ``Environment`` (credits silenced,
    objects may share a name with a type, as ``cabinet - cabinet`` does).

    Attributes: env, types (name -> UserType), fluents (name -> Fluent), constants (symbol -> Object),
    actions (operator name -> InstantaneousAction).
    """

    def __init__(self, domain: SymbolicDomain, env: Any = None):
        from unified_planning.environment import Environment
        from unified_planning.model import Fluent, InstantaneousAction, Object

        self.domain = domain
        if env is None:
            env = Environment()
            env.credits_stream = None
            env.error_used_name = False
        self.env = env
        tm = env.type_manager
        self.types: dict[str, Any] = {}
        for t, parent in domain.types:
            self.types[t] = tm.UserType(t, None if parent == "object" else self.types[parent])
        self.fluents: dict[str, Any] = {}
        for name, sig in domain.predicates:
            self.fluents[name] = Fluent(
                name, tm.BoolType(), _signature=OrderedDict((p, self.types[t]) for p, t in sig), environment=env
            )
        self.constants: dict[str, Any] = {}
        for s in domain.symbols:
            if s.pddl_type:
                self.constants[s.name] = Object(s.name, self.types[s.pddl_type], env)
        em = env.expression_manager
        self.actions: dict[str, Any] = {}
        for op in domain.operators:
            a = InstantaneousAction(
                op.name, _parameters=OrderedDict((p, self.types[t]) for p, t in op.parameters), _env=env
            )
            params = a.parameters
            objs, g = params[:-1], params[-1]
            scope = dict(zip(op.roles, objs, strict=True))
            scope["g"] = g
            f = self.fluents
            if op.mode == HAND_OBJECT:
                a.add_precondition(f[HAND_EMPTY]())
            else:
                a.add_precondition(f[HOLDING](objs[0], g))
            all_of_type = [s.name for s in domain.symbols if s.pddl_type == op.grasp_type]
            if set(op.grasp_symbols) != set(all_of_type):
                a.add_precondition(em.Or(*[em.Equals(g, self.constants[s]) for s in op.grasp_symbols]))
            for text, extra in zip(op.conditions, self._extras_for(op), strict=True):
                a.add_precondition(self.condition_from_text(text, scope, extra))
            a.add_precondition(em.Not(f[op.blocked_predicate](*params)))
            if op.mode == HAND_OBJECT:
                a.add_effect(f[HOLDING](objs[0], g), True)
                a.add_effect(f[HAND_EMPTY](), False)
            else:
                a.add_effect(f[op.relation](objs[0], objs[1]), True)
                a.add_effect(f[HOLDING](objs[0], g), False)
                a.add_effect(f[HAND_EMPTY](), True)
            self.actions[op.name] = a

    def _extras_for(self, op: Operator) -> list[ExtraPrecondition]:
        roles = dict(zip(op.roles, op.categories, strict=True))
        return [e for e in self.domain.spec.preconditions if e.matches(op.skill, roles)]

    # ------------------------------------------------------------------------------------------ problems

    def new_problem(self, name: str = "problem") -> Any:
        """A unified-planning ``Problem`` holding the domain (fluents default false, actions, constants)."""
        from unified_planning.model import Problem

        p = Problem(name, self.env)
        for fl in self.fluents.values():
            p.add_fluent(fl, default_initial_value=False)
        p.add_actions(list(self.actions.values()))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # objects named like their type
            p.add_objects(list(self.constants.values()))
        return p

    def domain_pddl(self) -> str:
        """The domain written by unified-planning's ``PDDLWriter`` (deterministic: constants in symbol
        order, every grasp symbol a constant)."""
        from unified_planning.io import PDDLWriter

        problem = self.new_problem(self.domain.name)
        w = PDDLWriter(problem)
        consts: dict[Any, list[Any]] = {}
        for o in self.constants.values():
            consts.setdefault(o.type, []).append(o)
        w.domain_objects = consts  # the writer keeps sets (hash order); give it ordered lists
        return w.get_domain()

    # ------------------------------------------------------------------------------------------ conditions

    def condition_from_text(self, text: str, scope: Mapping[str, Any], extra: ExtraPrecondition | None = None) -> Any:
        path = self.domain.spec.path or SPEC_FILE
        offset = (extra.line - 1) if extra is not None and extra.line else 0
        exprs = read_sexprs(text, path, line_offset=offset)
        if len(exprs) != 1:
            raise PDDLError(path, extra.line if extra else None, text, "a condition must be one expression")
        return self.condition(exprs[0], dict(scope), self.constants, path)

    def condition(self, e: SExpr, scope: dict[str, Any], objects: Mapping[str, Any], path: str) -> Any:
        """A UP boolean expression from a PDDL condition (and, or, not, imply, exists, forall, =, atoms).
        ``scope``: variable name (without ``?``) -> UP Parameter/Variable; ``objects``: name -> Object."""
        from unified_planning.model import Variable

        em = self.env.expression_manager
        if isinstance(e, Sym):
            raise PDDLError(path, e.line, e.text, "expected a parenthesised condition")
        head = e.head()
        args = e.items[1:]
        if head is None:
            raise PDDLError(path, e.line, "(", "expected a predicate or connective after '('")
        if head == "and":
            return em.And(*[self.condition(a, scope, objects, path) for a in args]) if args else em.TRUE()
        if head == "or":
            return em.Or(*[self.condition(a, scope, objects, path) for a in args]) if args else em.FALSE()
        if head in ("not", "imply"):
            want = 1 if head == "not" else 2
            if len(args) != want:
                raise PDDLError(path, e.line, head, f"'{head}' takes {want} argument(s), got {len(args)}")
            parts = [self.condition(a, scope, objects, path) for a in args]
            return em.Not(parts[0]) if head == "not" else em.Implies(*parts)
        if head in ("exists", "forall"):
            if len(args) != 2 or not isinstance(args[0], SList):
                raise PDDLError(path, e.line, head, f"'{head}' takes a variable list and a condition")
            inner = dict(scope)
            variables = []
            for name, tname, line in typed_list(args[0].items, path, var=True):
                if tname not in self.types:
                    raise PDDLError(path, line, tname, f"unknown type; valid types: {', '.join(sorted(self.types))}")
                v = Variable(name, self.types[tname], self.env)
                inner[name] = v
                variables.append(v)
            body = self.condition(args[1], inner, objects, path)
            return em.Exists(body, *variables) if head == "exists" else em.Forall(body, *variables)
        terms = [self._term(a, scope, objects, path) for a in args]
        if head == "=":
            if len(terms) != 2:
                raise PDDLError(path, e.line, "=", f"'=' takes 2 arguments, got {len(terms)}")
            return em.Equals(terms[0], terms[1])
        if head not in self.fluents:
            raise PDDLError(
                path, e.items[0].line, head, f"unknown predicate; valid predicates: {', '.join(self.fluents)}"
            )
        fl = self.fluents[head]
        if len(terms) != fl.arity:
            raise PDDLError(
                path, e.items[0].line, head, f"predicate {head!r} takes {fl.arity} argument(s), got {len(terms)}"
            )
        for a, t, p in zip(args, terms, fl.signature, strict=True):
            if not p.type.is_compatible(t.type):
                raise PDDLError(path, a.line, str(a), f"argument of type {t.type} where {head!r} expects {p.type}")
        return fl(*terms)

    def _term(self, a: SExpr, scope: Mapping[str, Any], objects: Mapping[str, Any], path: str) -> Any:
        em = self.env.expression_manager
        if not isinstance(a, Sym):
            raise PDDLError(path, a.line, a.first_token(), "expected an object or variable, not a list")
        if a.text.startswith("?"):
            v = scope.get(a.text[1:])
            if v is None:
                raise PDDLError(
                    path, a.line, a.text, f"unbound variable; in scope: {', '.join('?' + k for k in scope)}"
                )
            return em.auto_promote(v)[0]
        o = objects.get(a.text)
        if o is None:
            raise PDDLError(path, a.line, a.text, f"unknown object; valid objects: {', '.join(sorted(objects))}")
        return em.ObjectExp(o)
