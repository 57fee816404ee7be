"""Planning problems: a PDDL problem file plus a scene spec a user can edit without Python.

``load_problem("problems/table_clear_hard.pddl")`` reads the PDDL problem (objects typed by category,
init, goal) with a line-tracking tokenizer, checks it against the emitted domain (``domain.json`` beside
``domain.pddl``; the library is not built), reads the scene spec ``<stem>.scene.json`` beside it and
returns a :class:`Problem`. The formats are documented in ``problems/README.md``.

Every mistake is a ``PDDLError`` naming the file, the line and the offending token: syntax (unbalanced
parentheses, missing sections), unknown predicates / objects / types (listing the valid ones), wrong
arity, type mismatches and objects the scene spec does not have.

Goals are a conjunction of positive atoms. An argument of a grasp-symbol type may be left open with
``exists`` -- ``(exists (?g - mug-grasp) (holding mug ?g))``, "hold the mug by any grasp" -- and the
atom is then stored without it: ``("holding", "mug")``.

Scene construction (``Problem.make_scene``) is ground truth: it builds a ``nodtamp.tasks`` task from the
spec and is the one place here that imports ``nodtamp.tasks`` (lazily, inside the methods); loading,
checking and skeleton planning never do.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError, PDDLError, UnknownNameError
from nodtamp.planning.domain import SymbolicDomain, load_domain
from nodtamp.planning.sexpr import SExpr, SList, Sym, read_sexprs, typed_list

__all__ = ["Atom", "ObjectSpec", "Problem", "SceneSpec", "load_problem", "parse_problem"]

Atom = tuple[str, ...]
"""A ground atom ``("in", "mug_0", "cabinet")``; a goal atom may omit trailing grasp-symbol arguments."""

SCENE_FORMAT_VERSION = 1
SCENE_SUFFIX = ".scene.json"
RESTING = ("upright", "lying")


# ================================================================================================ scene spec


@dataclass(frozen=True)
class ObjectSpec:
    """One object of an explicit scene spec.

    name, category; instance: ``"demo"``, ``"test"`` (held-out set ``seed % n``), ``{"test": i}`` (fixed
    held-out index), ``{"test_offset": k}`` (index ``(seed + k) % n``), ``{"train": i}``,
    ``{"params": {...}}`` (procedural parameters, metres) or, for a cabinet, ``{"for_mug": name,
    "clearance": m}`` (``Cabinet.for_mug`` of that mug); x, y: placement range (metres, world frame);
    yaw: radians (the file gives ``yaw_deg``, or ``yaw`` in radians); resting: ``upright`` or ``lying``
    (a frame on its side, as in ToolHang). Receptacles are static bodies (the simulator's default).
    """

    name: str
    category: str
    instance: Any
    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] = (0.0, 0.0)
    resting: str = "upright"


@dataclass(frozen=True)
class SceneSpec:
    """Where a problem's objects stand (``<stem>.scene.json``).

    Either ``task`` (a built-in benchmark's layout, ``split`` ``test`` or ``demo``; the problem's objects
    must be the task's roles) or ``objects`` (explicit placement ranges and instances). ``reach``: atoms
    whose grasps / placements must be within the Panda's reach in a drawn layout (default: the goal);
    ``placement_order``: the order objects are drawn in (default: receptacles first, then the rest, as
    listed); ``domain``: the domain folder (resolved); ``path``: the spec file.
    """

    path: str
    task: str | None = None
    split: str = "test"
    objects: tuple[ObjectSpec, ...] = ()
    reach: tuple[Atom, ...] | None = None
    placement_order: tuple[str, ...] = ()
    settle_s: float = 0.5
    domain: str | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise UnknownNameError(f"object of scene spec {self.path}", name, self.names)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SceneSpec:
        p = Path(path)
        if not p.exists():
            raise InvalidInputError(
                "scene spec", f"{p} missing", f"a {SCENE_SUFFIX} beside the problem (see problems/README.md)"
            )
        text = p.read_text()
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise PDDLError(str(p), e.lineno, None, f"invalid JSON: {e.msg}") from None
        return cls.from_dict(d, str(p), text)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "<scene spec>", text: str = "") -> SceneSpec:
        def err(msg: str, key: str | None = None, token: str | None = None) -> PDDLError:
            line = None
            if key is not None and text:
                i = text.find(json.dumps(key))
                line = None if i < 0 else text.count("\n", 0, i) + 1
            return PDDLError(path, line, token, msg)

        if not isinstance(d, Mapping):
            raise err("a scene spec is a JSON object")
        version = d.get("format_version", SCENE_FORMAT_VERSION)
        if version != SCENE_FORMAT_VERSION:
            raise err(f"format_version must be {SCENE_FORMAT_VERSION}", "format_version", str(version))
        known = {
            "format_version",
            "about",
            "task",
            "split",
            "objects",
            "reach",
            "placement_order",
            "settle_s",
            "domain",
        }
        for k in d:
            if k not in known:
                raise err(f"unknown key; valid keys: {', '.join(sorted(known))}", k, k)
        split = str(d.get("split", "test"))
        if split not in ("test", "demo"):
            raise err("split must be 'test' or 'demo'", "split", split)
        domain = d.get("domain")
        if domain is not None:
            domain = str((Path(path).parent / str(domain)).resolve())
        reach = None
        if "reach" in d:
            if not isinstance(d["reach"], list) or not all(isinstance(a, list) and a for a in d["reach"]):
                raise err('reach is a list of atoms such as ["in", "mug_0", "bin_0"]', "reach")
            reach = tuple(tuple(str(x) for x in a) for a in d["reach"])
        task = d.get("task")
        if task is not None:
            if "objects" in d:
                raise err("give either 'task' or 'objects', not both", "objects")
            return cls(
                path=path,
                task=str(task),
                split=split,
                reach=reach,
                domain=domain,
                raw=dict(d),
                settle_s=float(d.get("settle_s", 0.5)),
            )
        objs = d.get("objects")
        if not isinstance(objs, list) or not objs:
            raise err("a scene spec needs 'task' (a benchmark layout) or a non-empty 'objects' list")
        out = []
        for i, o in enumerate(objs):
            if not isinstance(o, Mapping) or "name" not in o or "category" not in o:
                raise err(f"objects[{i}] needs 'name' and 'category'", "objects")
            name = str(o["name"])
            okeys = {"name", "category", "instance", "x", "y", "yaw_deg", "yaw", "resting", "about"}
            for k in o:
                if k not in okeys:
                    raise err(f"unknown key of object {name!r}; valid keys: {', '.join(sorted(okeys))}", k, k)

            def interval(key: str, scale: float = 1.0, default: Any = None, o=o, name=name) -> tuple[float, float]:
                v = o.get(key, default)
                if (
                    not isinstance(v, (list, tuple))
                    or len(v) != 2
                    or not all(isinstance(x, (int, float)) for x in v)
                    or v[0] > v[1]
                ):
                    raise err(f"{key} of object {name!r} must be [low, high]", name, str(v))
                return float(v[0]) * scale, float(v[1]) * scale

            if "x" not in o or "y" not in o:
                raise err(f"object {name!r} needs a placement range 'x' and 'y' ([low, high] metres)", name, name)
            yaw = interval("yaw", 1.0) if "yaw" in o else interval("yaw_deg", math.pi / 180.0, [0.0, 0.0])
            resting = str(o.get("resting", "upright"))
            if resting not in RESTING:
                raise err(f"resting of {name!r} must be one of {', '.join(RESTING)}", name, resting)
            if resting == "lying" and o["category"] != "frame":
                raise err(f"resting 'lying' is for frames; {name!r} is a {o['category']}", name, resting)
            inst = o.get("instance", "test")
            _check_instance_spec(inst, name, str(o["category"]), lambda m, tok, name=name: err(m, name, tok))
            out.append(ObjectSpec(name, str(o["category"]), inst, interval("x"), interval("y"), yaw, resting))
        names = [o.name for o in out]
        dup = [n for n in names if names.count(n) > 1]
        if dup:
            raise err(f"object {dup[0]!r} is listed twice", dup[0], dup[0])
        for o in out:
            if isinstance(o.instance, Mapping) and "for_mug" in o.instance:
                ref = str(o.instance["for_mug"])
                if ref not in names or next(x for x in out if x.name == ref).category != "mug":
                    raise err(
                        f"for_mug of {o.name!r} must name a mug of this spec; mugs: "
                        f"{', '.join(x.name for x in out if x.category == 'mug')}",
                        o.name,
                        ref,
                    )
        order = tuple(str(x) for x in d.get("placement_order", ()))
        for n in order:
            if n not in names:
                raise err(f"placement_order names an unknown object; objects: {', '.join(names)}", "placement_order", n)
        return cls(
            path=path,
            task=None,
            split=split,
            objects=tuple(out),
            reach=reach,
            placement_order=order,
            settle_s=float(d.get("settle_s", 0.5)),
            domain=domain,
            raw=dict(d),
        )


def _check_instance_spec(inst: Any, name: str, category: str, err: Any) -> None:
    if inst in ("demo", "test"):
        return
    if isinstance(inst, Mapping) and len(inst) >= 1:
        keys = set(inst)
        if keys <= {"test"} or keys <= {"test_offset"} or keys <= {"train"}:
            v = next(iter(inst.values()))
            if isinstance(v, int) and v >= 0:
                return
            raise err(f"instance index of {name!r} must be an integer >= 0", str(v))
        if keys == {"params"} and isinstance(inst["params"], Mapping):
            return
        if "for_mug" in keys and keys <= {"for_mug", "clearance"}:
            if category != "cabinet":
                raise err(f"'for_mug' makes a cabinet; {name!r} is a {category}", "for_mug")
            return
    raise err(
        f'instance of {name!r} must be "demo", "test", {{"test": i}}, {{"test_offset": k}}, '
        '{"train": i}, {"params": {...}} or {"for_mug": name}',
        str(inst),
    )


# ================================================================================================ problem


@dataclass(frozen=True)
class Problem:
    """A planning problem: PDDL objects / init / goal over a domain, and the scene spec its layouts come from.

    path: the ``.pddl`` file; name: ``(problem NAME)``; domain: the ``SymbolicDomain``; objects: name ->
    category; init / goal: atoms (tuples); scene_spec: the ``SceneSpec``.
    """

    path: str
    name: str
    domain: SymbolicDomain
    objects: Mapping[str, str]
    init: tuple[Atom, ...]
    goal: tuple[Atom, ...]
    scene_spec: SceneSpec

    @property
    def domain_dir(self) -> str:
        """The domain folder (demos, ``symbolic.json``, ``domain.pddl``)."""
        return self.domain.directory

    @property
    def scene_goal(self) -> tuple[Atom, ...]:
        """The goal over scene objects only (grasp symbols dropped): what ``check_scene_goal`` judges."""
        consts = {s.name for s in self.domain.grasp_symbols()}
        return tuple(tuple(x for x in a if x not in consts) for a in self.goal)

    def make_scene(self, seed: int, split: str | None = None) -> Any:
        """A seeded layout (``nodtamp.tasks.Scene``) whose goal is this problem's goal, so
        ``nodtamp.tasks.check_scene_goal`` judges it. ``split`` overrides the spec's (``test`` / ``demo``)."""
        import dataclasses

        split = split or self.scene_spec.split
        if self.scene_spec.task is not None:
            from nodtamp.tasks import get_task

            scene = get_task(self.scene_spec.task).make_scene(int(seed), split=split)
            meta = {**scene.meta, "problem": self.path, "task_layout": self.scene_spec.task}
            return dataclasses.replace(scene, goal=self.scene_goal, meta=meta)
        task = _spec_task(self)
        scene = task.make_scene(int(seed), split=split)
        return dataclasses.replace(scene, settle_s=self.scene_spec.settle_s, meta={**scene.meta, "problem": self.path})

    def make_backend(self, seed: int, split: str | None = None, **kwargs: Any) -> Any:
        """A ``PyBulletBackend`` with ``make_scene(seed)`` loaded, judging the goal (kwargs: gui, cameras,
        settle_s, mesh_cache_dir)."""
        from nodtamp.tasks.task import make_scene_backend

        return make_scene_backend(self.make_scene(seed, split), **kwargs)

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
    _check_scene_objects(objects, obj_line, spec, path, sections[":objects"].line)

    typed = {**objects, **{k: v for k, v in consts.items() if v}}
    init = tuple(_atom(a, dom, typed, path, {}) for a in sections[":init"].items[1:])
    goal = _goal(sections[":goal"], dom, typed, path)
    return Problem(path=path, name=name, domain=dom, objects=objects, init=init, goal=goal, scene_spec=spec)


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


def _check_scene_objects(
    objects: Mapping[str, str], lines: Mapping[str, int], spec: SceneSpec, path: str, section_line: int
) -> None:
    if spec.task is not None:
        try:
            from nodtamp.tasks import TASKS
        except ImportError as e:  # pragma: no cover
            raise InvalidInputError("task layout", spec.task, f"an importable nodtamp.tasks ({e})") from e
        if spec.task not in TASKS:
            raise UnknownNameError(f"task in {spec.path}", spec.task, TASKS)
        roles = TASKS[spec.task].roles
    else:
        roles = {o.name: o.category for o in spec.objects}
    where = f"task {spec.task}" if spec.task else f"scene spec {spec.path}"
    for n, cat in objects.items():
        if n not in roles:
            raise PDDLError(path, lines[n], n, f"object not in the {where}; its objects: {', '.join(roles)}")
        if roles[n] != cat:
            raise PDDLError(path, lines[n], n, f"object is a {roles[n]} in the {where}, not a {cat}")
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


# ================================================================================================ scenes (ground truth)


def _reach_poses_ok(atoms: Sequence[Atom], placements: Mapping[str, Any], instances: Mapping[str, Any]) -> bool:
    """The grasps / placements each atom needs are within the Panda's reach (the tasks' feasibility
    checks, by relation and categories; a mug for the cabinet also needs its handle approach clear of the
    cabinet); atoms over objects without such a check pass."""
    from nodtamp.tasks.mug_insertion import cabinet_insertion_reachable, handle_approach_clear
    from nodtamp.tasks.mug_picking import mug_grasps_reachable
    from nodtamp.tasks.table_clear import bin_drop_reachable
    from nodtamp.tasks.task import offset_along_approach, reachable
    from nodtamp.tasks.tool_hang import frame_grasp_tcp, frame_stand_pose

    for atom in atoms:
        rel, *args = atom
        cats = tuple(instances[a].category for a in args if a in instances)
        if len(cats) != len(args):
            continue
        if rel == "holding" and cats == ("mug",):
            ok = mug_grasps_reachable(instances[args[0]], placements[args[0]], ("handle_grasp", "rim_grasp"))
        elif rel == "in" and cats == ("mug", "cabinet"):
            m, c = args
            ok = (
                mug_grasps_reachable(instances[m], placements[m], ("handle_grasp",))
                and handle_approach_clear(instances[m], placements[m], instances[c], placements[c])
                and cabinet_insertion_reachable(instances[m], instances[c], placements[c])
            )
        elif rel == "in" and cats == ("mug", "bin"):
            m, b = args
            ok = mug_grasps_reachable(instances[m], placements[m], ("rim_grasp",)) and bin_drop_reachable(
                instances[m], instances[b], placements[b]
            )
        elif rel == "in" and cats == ("frame", "stand"):
            f, s = args
            G = placements[f] @ frame_grasp_tcp(instances[f])
            G_in = frame_stand_pose(instances[f], instances[s], placements[s]) @ frame_grasp_tcp(instances[f])
            above = G_in.copy()
            above[2, 3] += 0.05
            ok = reachable([G, offset_along_approach(G, 0.1), G_in, above])
        else:
            continue
        if not ok:
            return False
    return True


def _spec_task(problem: Problem) -> Any:
    """A ``nodtamp.tasks.Task`` built from an explicit scene spec (seeded layouts, footprint rejection,
    reachability of the ``reach`` atoms)."""
    from nodtamp.shapes import Cabinet, get_family
    from nodtamp.tasks.scene import instance_from_dict
    from nodtamp.tasks.task import PlacementRange, Task
    from nodtamp.tasks.tool_hang import frame_resting_pose

    spec = problem.scene_spec
    objs = spec.objects
    derived = [o for o in objs if isinstance(o.instance, Mapping) and "for_mug" in o.instance]
    fixtures = [o.name for o in objs if o.category in ("cabinet", "bin", "stand")]
    order = spec.placement_order or tuple(fixtures + [o.name for o in objs if o.name not in fixtures])
    order = tuple(order) + tuple(o.name for o in objs if o.name not in order)
    reach = spec.reach if spec.reach is not None else problem.scene_goal

    def resolve(o: ObjectSpec, index: int | None) -> Any:
        fam = get_family(o.category)
        inst = o.instance
        if inst == "demo" or index is None and inst == "test":
            return fam.demo_instance()
        if inst == "test":
            tests = fam.test_instances()
            return tests[index % len(tests)]
        key = next(iter(inst))
        if key == "params":
            return instance_from_dict({"category": o.category, "name": o.name, "params": inst["params"]})
        if key == "train":
            tr = fam.train_instances()
            return tr[int(inst["train"]) % len(tr)]
        tests = fam.test_instances()
        if key == "test":
            return tests[int(inst["test"]) % len(tests)]
        if index is None:  # demo split: test-indexed objects take the demo instance
            return fam.demo_instance()
        return tests[(index + int(inst["test_offset"])) % len(tests)]

    class SpecTask(Task):
        name = problem.name
        description = f"problem {problem.path}"
        roles = {o.name: o.category for o in objs}
        reset_ranges = {o.name: PlacementRange(o.x, o.y, o.yaw) for o in objs}
        placement_order = order

        def demo_instances(self) -> dict[str, Any]:
            return {o.name: resolve(o, None) for o in objs if o not in derived}

        def test_instances(self) -> list[dict[str, Any]]:
            n = len(get_family("mug").test_instances())
            return [{o.name: resolve(o, i) for o in objs if o not in derived} for i in range(n)]

        def complete_instances(self, given: Mapping[str, Any]) -> dict[str, Any]:
            out = dict(given)
            for o in derived:
                if o.name not in out:
                    kw = {"clearance": float(o.instance["clearance"])} if "clearance" in o.instance else {}
                    out[o.name] = Cabinet.for_mug(out[o.instance["for_mug"]], **kw)
            return super().complete_instances(out)

        def goal(self) -> tuple[tuple[str, ...], ...]:
            return problem.scene_goal

        def resting_pose(self, name: str, instance: Any) -> Any:
            if spec.object(name).resting == "lying":
                return frame_resting_pose(instance)
            return super().resting_pose(name, instance)

        def _feasible(self, placements: Mapping[str, Any], instances: Mapping[str, Any]) -> bool:
            return _reach_poses_ok(reach, placements, instances)

    return SpecTask()
