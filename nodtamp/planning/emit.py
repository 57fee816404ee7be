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

``write_domain`` writes ``domain.pddl`` (unified-planning's ``PDDLWriter``, see ``nodtamp.planning.up``)
and ``domain.json`` beside it; ``nodtamp.planning.domain.load_domain`` reads them back. Emission is
deterministic.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nodtamp.errors import DemoFormatError, InvalidInputError
from nodtamp.planning.domain import (
    HAND_EMPTY,
    HOLDING,
    JSON_FILE,
    PDDL_FILE,
    ROLE_VARS,
    ConstraintSymbol,
    Member,
    Operator,
    SymbolicDomain,
)
from nodtamp.planning.domain_spec import SPEC_FILE, DomainSpec
from nodtamp.planning.up import UPDomain
from nodtamp.skills.modes import GRIPPER, HAND_OBJECT, OBJECT_OBJECT

if TYPE_CHECKING:  # pragma: no cover
    from nodtamp.skills import Skill, SkillLibrary

__all__ = [
    "DEFAULT_SYMBOL_THRESHOLD",
    "ConstraintGroup",
    "build_domain",
    "constraint_groups",
    "emit_domain",
    "skill_relation",
    "format_distance_table",
    "write_domain",
]

DEFAULT_SYMBOL_THRESHOLD = 0.6


# ================================================================================================ symbols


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
        first = members[0]
        relation = skill_relation(spec, skill_type, mode, first.label, first.segment.path or f"<demo {first.demo}>")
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
    UPDomain(domain)  # validates the hand-written conditions (PDDLError with the spec's file and line)
    return domain


def skill_relation(spec: DomainSpec, skill_type: str, mode: str, label: str, path: str) -> str:
    """The predicate skill type ``skill_type`` adds, from ``symbolic.json``'s ``relations``. A type it does
    not list is a ``DemoFormatError`` naming the demo file ``path``, the skill ``label`` and the line to add."""
    known = dict(spec.relations)
    if skill_type in known:
        return known[skill_type]
    line = f'"{skill_type}": "{"on" if mode == OBJECT_OBJECT else HOLDING}"'
    existing = ", ".join(repr(v) for v in dict.fromkeys(known.values()) if v != HOLDING) or "'on'"
    raise DemoFormatError(
        path,
        f"skill {label!r} is of type {skill_type!r}, which {spec.path or SPEC_FILE} does not relate to a "
        f'predicate; add the line {line} to its "relations" (the relation the skill makes true: one of '
        f"{existing}, or a new word, which becomes a predicate); a skill's type is its label's last word "
        f'unless its label in the demo\'s .json sets "type"',
    )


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
    pddl.write_text(UPDomain(domain).domain_pddl())
    js.write_text(domain.to_json())
    return pddl, js
