"""Scenes from problems: a problem's scene spec -> a seeded ground-truth layout, and a backend on it.

``make_scene(problem, seed)`` is the one entry from a parsed ``nodtamp.planning.Problem`` to ground
truth: a spec naming a built-in task (``{"task": "TableClearHard"}``) draws that task's layout with the
problem's goal; an explicit spec (``objects``) becomes a :class:`~nodtamp.tasks.task.Task` of its own
(seeded layouts, footprint rejection, reachability of the ``reach`` atoms). ``make_backend(problem,
seed)`` loads that scene into a ``PyBulletBackend`` that judges the goal. The planner never imports
this module; a caller that wants a simulated run builds the backend here and hands it in.

Parsing (``nodtamp.planning.load_problem``) does not know the tasks, so a task layout is checked here,
when the scene is made: an unknown task name is an ``UnknownNameError`` listing the tasks, and problem
objects that are not the task's roles a ``PDDLError`` at their line of the problem file.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.planning.problem import Atom, Problem, check_scene_objects
from nodtamp.planning.scene_spec import ObjectSpec, SceneSpec
from nodtamp.shapes import Cabinet, MeshObject, get_family
from nodtamp.tasks.mug_insertion import cabinet_insertion_reachable, handle_approach_clear
from nodtamp.tasks.mug_picking import mug_grasps_reachable
from nodtamp.tasks.registry import TASKS, get_task
from nodtamp.tasks.scene import Scene, instance_from_dict
from nodtamp.tasks.table_clear import bin_drop_reachable
from nodtamp.tasks.task import PlacementRange, Task, make_scene_backend, offset_along_approach, reachable
from nodtamp.tasks.tool_hang import frame_grasp_tcp, frame_resting_pose, frame_stand_pose

__all__ = ["make_backend", "make_scene", "scene_from_spec_file"]


def make_scene(problem: Problem, seed: int, split: str | None = None) -> Scene:
    """A seeded layout (``nodtamp.tasks.Scene``) whose goal is ``problem``'s goal, so
    ``nodtamp.tasks.task.check_scene_goal`` judges it. ``split`` overrides the spec's (``test`` / ``demo``).

    Raises ``UnknownNameError`` for a spec naming no built-in task and ``PDDLError`` (problem file, line)
    when the problem's objects are not that task's roles."""
    spec = problem.scene_spec
    split = split or spec.split
    if spec.task is not None:
        _check_task_objects(problem)
        scene = get_task(spec.task).make_scene(int(seed), split=split)
        meta = {**scene.meta, "problem": problem.path, "task_layout": spec.task}
        return dataclasses.replace(scene, goal=problem.scene_goal, meta=meta)
    task = _spec_task(spec, problem.name, problem.scene_goal, f"problem {problem.path}")
    scene = task.make_scene(int(seed), split=split)
    return dataclasses.replace(scene, settle_s=spec.settle_s, meta={**scene.meta, "problem": problem.path})


def scene_from_spec_file(
    path: str | os.PathLike[str], seed: int, goal: Sequence[Atom] = (), split: str | None = None
) -> Scene:
    """A seeded layout of an explicit scene spec file without a PDDL problem (e.g. to record a demo of a
    relation the domain does not know yet): the spec's objects in their ranges, ``goal`` atoms as the
    scene's goal. Raises ``PDDLError`` for a malformed spec and ``InvalidInputError`` for a task layout."""
    spec = SceneSpec.load(path)
    if spec.task is not None:
        raise InvalidInputError(f"scene spec {spec.path}", f"task {spec.task!r}", "an explicit 'objects' list")
    name = Path(path).name.removesuffix(".json").removesuffix(".scene")
    task = _spec_task(spec, name, tuple(tuple(a) for a in goal), f"scene spec {spec.path}")
    scene = task.make_scene(int(seed), split=split or spec.split)
    return dataclasses.replace(scene, settle_s=spec.settle_s, meta={**scene.meta, "scene_spec": spec.path})


def make_backend(problem: Problem, seed: int, split: str | None = None, **kwargs: Any) -> Any:
    """A ``PyBulletBackend`` with ``make_scene(problem, seed, split)`` loaded, judging the goal (kwargs: gui,
    cameras, settle_s, mesh_cache_dir)."""
    return make_scene_backend(make_scene(problem, seed, split), **kwargs)


def _check_task_objects(problem: Problem) -> None:
    """The spec's task exists and the problem declares exactly its roles (the part of the problem check
    that needs the task classes)."""
    spec = problem.scene_spec
    if spec.task not in TASKS:
        raise UnknownNameError(f"task in {spec.path}", spec.task, TASKS)
    roles = TASKS[spec.task].roles
    check_scene_objects(
        problem.objects, problem.object_lines, roles, f"task {spec.task}", problem.path, problem.objects_line
    )


def _reach_poses_ok(atoms: Sequence[Atom], placements: Mapping[str, Any], instances: Mapping[str, Any]) -> bool:
    """The grasps / placements each atom needs are within the Panda's reach (the tasks' feasibility
    checks, by relation and categories; a mug for the cabinet also needs its handle approach clear of the
    cabinet); atoms over objects without such a check pass, as do atoms over mesh-file objects (which have no
    semantic frames to check)."""
    for atom in atoms:
        rel, *args = atom
        if any(isinstance(instances.get(a), MeshObject) for a in args):
            continue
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
        elif rel == "stacked" and cats == ("bowl", "bowl"):
            top, base = args
            G = placements[top] @ instances[top].frame("rim_grasp")
            T_stacked = np.array(placements[base], dtype=float)
            T_stacked[2, 3] += instances[top].nesting_height(instances[base]) + 0.01
            G_stacked = T_stacked @ instances[top].frame("rim_grasp")
            ok = reachable([G, offset_along_approach(G, 0.1), G_stacked, offset_along_approach(G_stacked, 0.12)])
        else:
            continue
        if not ok:
            return False
    return True


def _spec_task(spec: SceneSpec, name: str, goal: Sequence[Atom], description: str) -> Task:
    """A ``nodtamp.tasks.Task`` named ``name`` built from an explicit scene spec with ``goal`` (seeded
    layouts, footprint rejection, reachability of the ``reach`` atoms, default the goal)."""
    objs = spec.objects
    derived = [o for o in objs if isinstance(o.instance, Mapping) and "for_mug" in o.instance]
    fixtures = [o.name for o in objs if o.category in ("cabinet", "bin", "stand")]
    order = spec.placement_order or tuple(fixtures + [o.name for o in objs if o.name not in fixtures])
    order = tuple(order) + tuple(o.name for o in objs if o.name not in order)
    reach = spec.reach if spec.reach is not None else tuple(goal)
    task_name, task_description, task_goal = name, description, tuple(tuple(a) for a in goal)

    def resolve(o: ObjectSpec, index: int | None) -> Any:
        if o.mesh is not None:  # the same file in every split and trial
            return MeshObject(o.mesh, o.scale, mesh_category=o.category, name=o.name)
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
        name = task_name
        description = task_description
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
            return task_goal

        def resting_pose(self, name: str, instance: Any) -> Any:
            if spec.object(name).resting == "lying":
                return frame_resting_pose(instance)
            return super().resting_pose(name, instance)

        def _feasible(self, placements: Mapping[str, Any], instances: Mapping[str, Any]) -> bool:
            return _reach_poses_ok(reach, placements, instances)

    return SpecTask()
