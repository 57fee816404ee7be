"""Planning problems: a PDDL problem file plus a scene spec a user can edit without Python.

``load_problem("problems/table_clear_hard.pddl")`` reads the PDDL problem (objects typed by category,
init, goal) with a line-tracking tokenizer, checks it against the emitted domain (``domain.json`` beside
``domain.pddl``; the library is not built), reads the scene spec ``<stem>.scene.json`` beside it and
returns a :class:`Problem`. The formats are documented in ``problems/README.md``; scene specs are parsed
by ``nodtamp.planning.scene_spec``.

Every mistake is a ``PDDLError`` naming the file, the line and the offending token: syntax (unbalanced
parentheses, missing sections), unknown predicates / objects / types (listing the valid ones), wrong
arity, type mismatches and objects an explicit scene spec does not have.

Goals are a conjunction of positive atoms. An argument of a grasp-symbol type may be left open with
``exists`` -- ``(exists (?g - mug-grasp) (holding mug ?g))``, "hold the mug by any grasp" -- and the
atom is then stored without it: ``("holding", "mug")``.

Scene construction is ground truth and lives in ``nodtamp.tasks`` (``nodtamp.tasks.make_scene(problem,
seed)``); nothing here imports it. So a spec naming a built-in task layout (``{"task": "TableClearHard"}``)
is checked against that task -- its name, its objects -- when the scene is made, not here
(:func:`check_scene_objects` is the check both use).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError, PDDLError
from nodtamp.planning.domain import SymbolicDomain, load_domain
from nodtamp.planning.scene_spec import SCENE_SUFFIX, SceneSpec
from nodtamp.planning.sexpr import SExpr, SList, Sym, read_sexprs, typed_list

__all__ = ["Atom", "Problem", "check_scene_objects", "load_problem", "parse_problem"]

Atom = tuple[str, ...]
"""A ground atom ``("in", "mug_0", "cabinet")``; a goal atom may omit trailing grasp-symbol arguments."""

# ================================================================================================ problem


@dataclass(frozen=True)
class Problem:
    """A planning problem: PDDL objects / init / goal over a domain, and the scene spec its layouts come from.

    path: the ``.pddl`` file; name: ``(problem NAME)``; domain: the ``SymbolicDomain``; objects: name ->
    category; init / goal: atoms (tuples); scene_spec: the ``SceneSpec``; object_lines: name -> the line
    it is declared on; objects_line: the line of ``(:objects`` (both for errors found later, e.g. by
    ``nodtamp.tasks.make_scene`` against a task layout).
    """

    path: str
    name: str
    domain: SymbolicDomain
    objects: Mapping[str, str]
    init: tuple[Atom, ...]
    goal: tuple[Atom, ...]
    scene_spec: SceneSpec
    object_lines: Mapping[str, int] = field(default_factory=dict, compare=False, repr=False)
    objects_line: int | None = field(default=None, compare=False, repr=False)

    @property
    def domain_dir(self) -> str:
        """The domain folder (demos, ``symbolic.json``, ``domain.pddl``)."""
        return self.domain.directory

    @property
    def scene_goal(self) -> tuple[Atom, ...]:
        """The goal over scene objects only (grasp symbols dropped): what ``check_scene_goal`` judges."""
        consts = {s.name for s in self.domain.grasp_symbols()}
        return tuple(tuple(x for x in a if x not in consts) for a in self.goal)

    def __repr__(self) -> str:
        goal = " ".join("(" + " ".join(a) + ")" for a in self.goal)
        return f"Problem({self.name!r}, objects={dict(self.objects)}, goal={goal})"


def load_problem(
    path: str | os.PathLike[str],
    domain: SymbolicDomain | str | os.PathLike[str] | None = None,
    scene_spec: SceneSpec | str | os.PathLike[str] | None = None,
) -> Problem:
    """Read a PDDL problem and its scene spec (default ``<stem>.scene.json`` beside it).

    ``domain``: a ``SymbolicDomain`` or a domain folder; default: the spec's ``domain`` key, else
    ``<problem dir>/../domains/<name>`` for ``(:domain <name>)`` (a ``-domain`` suffix is ignored).
    """
    p = Path(path)
    if not p.exists():
        raise InvalidInputError("problem file", f"{p} missing", "a PDDL problem file")
    if scene_spec is None:
        scene_spec = p.with_name(p.name[: -len(p.suffix)] + SCENE_SUFFIX if p.suffix else p.name + SCENE_SUFFIX)
    spec = scene_spec if isinstance(scene_spec, SceneSpec) else SceneSpec.load(scene_spec)
    return parse_problem(p.read_text(), str(p), spec, domain)


def parse_problem(
    text: str, path: str, spec: SceneSpec, domain: SymbolicDomain | str | os.PathLike[str] | None = None
) -> Problem:
    """``load_problem`` on text (``path`` is only used for messages and for finding the domain)."""
    exprs = read_sexprs(text, path)
    if not exprs:
        raise PDDLError(path, 1, None, "empty problem file; expected (define (problem NAME) ...)")
    if len(exprs) > 1:
        extra = exprs[1]
        raise PDDLError(path, extra.line, _tok(extra), "text after the (define ...) expression")
    top = exprs[0]
    if not isinstance(top, SList) or top.head() != "define":
        raise PDDLError(path, top.line, _tok(top), "expected (define (problem NAME) ...)")
    items = top.items[1:]
    if not items or not isinstance(items[0], SList) or items[0].head() != "problem" or len(items[0].items) != 2:
        at = items[0] if items else top
        raise PDDLError(path, at.line, _tok(at), "expected (problem NAME) after define")
    name = str(items[0].items[1])
    sections: dict[str, SList] = {}
    valid = (":domain", ":requirements", ":objects", ":init", ":goal")
    for sec in items[1:]:
        if not isinstance(sec, SList) or sec.head() not in valid:
            head = sec.head() if isinstance(sec, SList) else str(sec)
            raise PDDLError(
                path, sec.line, head or _tok(sec), f"unknown problem section; valid sections: {', '.join(valid)}"
            )
        if sec.head() in sections:
            raise PDDLError(path, sec.line, sec.head(), "section given twice")
        sections[str(sec.head())] = sec
    for need in (":domain", ":objects", ":init", ":goal"):
        if need not in sections:
            raise PDDLError(path, top.line, "define", f"missing section ({need} ...)")

    dsec = sections[":domain"]
    if len(dsec.items) != 2 or not isinstance(dsec.items[1], Sym):
        raise PDDLError(path, dsec.line, ":domain", "expected (:domain NAME)")
    dname_tok = dsec.items[1]
    dname = dname_tok.text.removesuffix("-domain")
    dom = _resolve_domain(domain, spec, path, dname, dname_tok)
    if dname != dom.name:
        raise PDDLError(
            path, dname_tok.line, dname_tok.text, f"problem is for another domain; this domain is {dom.name!r}"
        )

    # Objects.
    consts = {s.name: s.pddl_type for s in dom.grasp_symbols()}
    objects: dict[str, str] = {}
    obj_line: dict[str, int] = {}
    for oname, tname, line in typed_list(sections[":objects"].items[1:], path, var=False):
        if tname not in dom.categories:
            valid_t = ", ".join(sorted(dom.categories))
            raise PDDLError(path, line, tname, f"unknown object type for {oname!r}; valid types: {valid_t}")
        if oname in objects:
            raise PDDLError(path, line, oname, "object declared twice")
        if oname in consts:
            raise PDDLError(path, line, oname, "name of a domain constant (grasp symbol)")
        objects[oname] = tname
        obj_line[oname] = line
    if spec.task is None:  # a task layout's objects are checked against the task by nodtamp.tasks.make_scene
        roles = {o.name: o.category for o in spec.objects}
        check_scene_objects(objects, obj_line, roles, f"scene spec {spec.path}", path, sections[":objects"].line)

    typed = {**objects, **{k: v for k, v in consts.items() if v}}
    init = tuple(_atom(a, dom, typed, path, {}) for a in sections[":init"].items[1:])
    goal = _goal(sections[":goal"], dom, typed, path)
    return Problem(
        path=path,
        name=name,
        domain=dom,
        objects=objects,
        init=init,
        goal=goal,
        scene_spec=spec,
        object_lines=obj_line,
        objects_line=sections[":objects"].line,
    )


def _tok(e: SExpr) -> str:
    return e.first_token() if isinstance(e, SList) else e.text


def _resolve_domain(domain: Any, spec: SceneSpec, path: str, dname: str, tok: Sym) -> SymbolicDomain:
    if isinstance(domain, SymbolicDomain):
        return domain
    if domain is not None:
        return load_domain(domain)
    d = Path(spec.domain) if spec.domain else Path(path).resolve().parent.parent / "domains" / dname
    if not (d / "domain.json").exists():
        raise PDDLError(
            path,
            tok.line,
            tok.text,
            f'no emitted domain at {d} (set "domain" in the scene spec or run `nodtamp emit-domain {d}`)',
        )
    return load_domain(d)


def check_scene_objects(
    objects: Mapping[str, str],
    lines: Mapping[str, int],
    roles: Mapping[str, str],
    where: str,
    path: str,
    section_line: int | None,
) -> None:
    """The problem's ``objects`` (name -> category) are exactly the layout's ``roles`` (name -> category):
    a ``PDDLError`` at the object's line (``lines``: name -> line) or at ``(:objects`` otherwise. ``where``
    names the layout in messages (``scene spec problems/x.scene.json``, ``task TableClearHard``)."""
    for n, cat in objects.items():
        if n not in roles:
            raise PDDLError(path, lines.get(n), n, f"object not in the {where}; its objects: {', '.join(roles)}")
        if roles[n] != cat:
            raise PDDLError(path, lines.get(n), n, f"object is a {roles[n]} in the {where}, not a {cat}")
    missing = [n for n in roles if n not in objects]
    if missing:
        raise PDDLError(
            path,
            section_line,
            ":objects",
            f"the {where} has objects the problem does not declare: {', '.join(missing)}",
        )


def _atom(
    e: SExpr,
    dom: SymbolicDomain,
    typed: Mapping[str, str],
    path: str,
    variables: Mapping[str, str],
    allow_open: bool = False,
) -> Atom:
    """A ground atom (variables allowed, and left out, only in grasp positions with ``allow_open``)."""
    if not isinstance(e, SList) or not e.items:
        raise PDDLError(path, e.line, _tok(e), "expected an atom (predicate arg ...)")
    head = e.head()
    if head is None:
        raise PDDLError(path, e.line, "(", "expected a predicate name after '('")
    if head in ("not", "or", "and", "exists", "forall", "imply", "when", "="):
        raise PDDLError(path, e.line, head, "expected a positive atom here")
    names = [n for n, _ in dom.predicates]
    if head not in names:
        raise PDDLError(path, e.items[0].line, head, f"unknown predicate; valid predicates: {', '.join(names)}")
    sig = dom.predicate(head)
    args = e.items[1:]
    if len(args) != len(sig):
        raise PDDLError(
            path,
            e.items[0].line,
            head,
            f"predicate {head!r} takes {len(sig)} argument(s) "
            f"({' '.join('?' + p + ' - ' + t for p, t in sig)}), got {len(args)}",
        )
    out = [head]
    for a, (pname, ptype) in zip(args, sig, strict=True):
        if not isinstance(a, Sym):
            raise PDDLError(path, a.line, _tok(a), "expected an object name, not a list")
        if a.text.startswith("?"):
            v = a.text[1:]
            if v not in variables:
                raise PDDLError(path, a.line, a.text, "unbound variable")
            if not allow_open or not dom.is_subtype(ptype, dom.spec.grasp_supertype):
                raise PDDLError(path, a.line, a.text, "variables may only stand for a grasp symbol in a goal")
            if not dom.is_subtype(variables[v], ptype):
                raise PDDLError(path, a.line, a.text, f"variable of type {variables[v]} where {head!r} expects {ptype}")
            continue
        if a.text not in typed:
            valid = ", ".join(sorted(typed))
            raise PDDLError(path, a.line, a.text, f"unknown object; valid objects: {valid}")
        t = typed[a.text]
        if not dom.is_subtype(t, ptype):
            raise PDDLError(
                path, a.line, a.text, f"{a.text!r} is a {t}; argument ?{pname} of {head!r} must be a {ptype}"
            )
        out.append(a.text)
    return tuple(out)


def _goal(sec: SList, dom: SymbolicDomain, typed: Mapping[str, str], path: str) -> tuple[Atom, ...]:
    if len(sec.items) != 2:
        raise PDDLError(path, sec.line, ":goal", "expected (:goal CONDITION)")
    body = sec.items[1]

    def conj(e: SExpr, variables: Mapping[str, str]) -> list[Atom]:
        if isinstance(e, SList) and e.head() == "and":
            return [x for a in e.items[1:] for x in conj(a, variables)]
        if isinstance(e, SList) and e.head() == "exists":
            if len(e.items) != 3 or not isinstance(e.items[1], SList):
                raise PDDLError(path, e.line, "exists", "expected (exists (?v - type) CONDITION)")
            inner = dict(variables)
            for v, t, line in typed_list(e.items[1].items, path, var=True):
                if t not in dom.type_names or not dom.is_subtype(t, dom.spec.grasp_supertype):
                    grasp_types = [n for n in dom.type_names if dom.parent(n) == dom.spec.grasp_supertype]
                    raise PDDLError(
                        path, line, t, f"goal variables range over grasp symbols; valid types: {', '.join(grasp_types)}"
                    )
                inner[v] = t
            return conj(e.items[2], inner)
        if isinstance(e, SList) and e.head() in ("or", "not", "forall", "imply", "when"):
            raise PDDLError(
                path, e.line, e.head(), "goals are a conjunction of positive atoms (with exists over grasp symbols)"
            )
        return [_atom(e, dom, typed, path, variables, allow_open=True)]

    atoms = conj(body, {})
    if not atoms:
        raise PDDLError(path, sec.line, ":goal", "empty goal")
    return tuple(dict.fromkeys(atoms))
