"""Scene specs: where a problem's objects stand (``<stem>.scene.json``), parsed and checked.

A spec names either a built-in task layout (``{"task": "TableClearHard", "split": "test"}``) or explicit
objects with placement ranges and instances; the format is documented in ``problems/README.md``. Every
mistake is a ``PDDLError`` naming the spec file, the line of the offending key and the token: unknown
keys, bad ranges, an unknown ``resting``, a ``for_mug`` that names no mug of the spec, and non-finite
numbers (NaN or infinity, which JSON readers accept) anywhere in it.

Only the text is checked here. Whether a task layout exists and has the problem's objects, and whether a
category has a shape family, is checked when the scene is made (``nodtamp.tasks.make_scene``), which is
ground truth the planner does not import.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nodtamp.errors import InvalidInputError, PDDLError, UnknownNameError

if TYPE_CHECKING:  # pragma: no cover
    from nodtamp.planning.problem import Atom

__all__ = ["MESH_SUFFIXES", "RESTING", "SCENE_FORMAT_VERSION", "SCENE_SUFFIX", "ObjectSpec", "SceneSpec"]

SCENE_FORMAT_VERSION = 1
SCENE_SUFFIX = ".scene.json"
RESTING = ("upright", "lying")
# The mesh files an object may be made from (read by ``nodtamp.shapes.MeshObject``).
MESH_SUFFIXES = (".obj", ".stl")


@dataclass(frozen=True)
class ObjectSpec:
    """One object of an explicit scene spec.

    name, category; instance: ``"demo"``, ``"test"`` (held-out set ``seed % n``), ``{"test": i}`` (fixed
    held-out index), ``{"test_offset": k}`` (index ``(seed + k) % n``), ``{"train": i}``,
    ``{"params": {...}}`` (procedural parameters, metres) or, for a cabinet, ``{"for_mug": name,
    "clearance": m}`` (``Cabinet.for_mug`` of that mug); x, y: placement range (metres, world frame);
    yaw: radians (the file gives ``yaw_deg``, or ``yaw`` in radians); resting: ``upright`` or ``lying``
    (a frame on its side, as in ToolHang). Receptacles are static bodies (the simulator's default).
    mesh: for an object made from a mesh file (the spec's ``"mesh"`` key), the file's absolute path
    (checked to exist; ``instance`` is then None), and ``scale`` its units -> metres factor.
    """

    name: str
    category: str
    instance: Any
    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] = (0.0, 0.0)
    resting: str = "upright"
    mesh: str | None = None
    scale: float = 1.0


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
        for k, v in d.items():
            if k == "objects" and isinstance(v, list):
                for o in v:
                    bad = _non_finite(o, "")
                    if bad is not None and isinstance(o, Mapping):
                        name = str(o.get("name", "?"))
                        raise err(f"{bad} of object {name!r} must be a finite number (not NaN or infinity)", name, bad)
                continue
            bad = _non_finite(v, k)
            if bad is not None:
                raise err(f"{bad} must be a finite number (not NaN or infinity)", k, bad)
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
            okeys = {"name", "category", "instance", "mesh", "scale", "x", "y", "yaw_deg", "yaw", "resting", "about"}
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
            mesh, scale = _mesh_spec(o, name, Path(path).parent, lambda m, tok, name=name: err(m, name, tok))
            inst = None if mesh is not None else o.get("instance", "test")
            if mesh is None:
                _check_instance_spec(inst, name, str(o["category"]), lambda m, tok, name=name: err(m, name, tok))
            out.append(
                ObjectSpec(name, str(o["category"]), inst, interval("x"), interval("y"), yaw, resting, mesh, scale)
            )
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


def _non_finite(value: Any, key: str) -> str | None:
    """The key path (``x``, ``instance.params.height``, ``x[1]``) of the first NaN or infinite number in a
    JSON value, None if every number is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        return key
    if isinstance(value, Mapping):
        for k, v in value.items():
            bad = _non_finite(v, f"{key}.{k}" if key else str(k))
            if bad is not None:
                return bad
    if isinstance(value, list):
        for i, v in enumerate(value):
            bad = _non_finite(v, f"{key}[{i}]")
            if bad is not None:
                return bad
    return None


def _mesh_spec(o: Mapping[str, Any], name: str, folder: Path, err: Any) -> tuple[str | None, float]:
    """The absolute path and scale of an object's ``mesh`` / ``scale`` keys ((None, 1.0) without ``mesh``);
    the path is relative to the spec's ``folder`` and must name an existing .obj or .stl file."""
    if "mesh" not in o:
        if "scale" in o:
            raise err(f"scale of {name!r} is for an object made from a mesh file; give 'mesh' too", "scale")
        return None, 1.0
    if "instance" in o:
        raise err(f"give {name!r} either 'mesh' (a mesh file) or 'instance' (a procedural shape), not both", "instance")
    mesh = o["mesh"]
    if not isinstance(mesh, str) or not mesh:
        raise err(f"mesh of {name!r} must be a path to an .obj or .stl file, relative to this spec", str(mesh))
    if Path(mesh).suffix.lower() not in MESH_SUFFIXES:
        raise err(f"mesh of {name!r} must be a {' or '.join(MESH_SUFFIXES)} file", mesh)
    p = (folder / mesh).resolve()
    if not p.is_file():
        raise err(f"mesh of {name!r}: no file {p}; give a path relative to this spec's folder", mesh)
    scale = o.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or scale <= 0:
        raise err(f"scale of {name!r} must be a number > 0 (mesh file units -> metres)", str(scale))
    return str(p), float(scale)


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
