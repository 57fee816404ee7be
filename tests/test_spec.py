"""Scenes from problems (nodtamp.tasks.spec): seeded layouts of every shipped problem, explicit specs,
task layouts checked against the problem, backends that judge the goal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import PDDLError, UnknownNameError
from nodtamp.planning.problem import load_problem, parse_problem
from nodtamp.planning.scene_spec import SceneSpec
from nodtamp.tasks import make_backend, make_scene
from nodtamp.tasks.spec import _spec_task
from nodtamp.tasks.task import check_scene_goal

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
DOMAIN_DIR = ROOT / "domains" / "tabletop"
# The suite_* problems draw their layouts in tests/test_problem_suite.py.
SHIPPED = sorted(p.name.removesuffix(".pddl") for p in PROBLEMS.glob("*.pddl") if not p.name.startswith("suite_"))

GOOD = """(define (problem p)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 - mug
    cabinet - cabinet
    bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet)
              (in mug_1 bin))))
"""


@pytest.fixture(scope="module")
def tch_spec():
    return SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")


def _scene(text, spec, domain):
    """Parse (which no longer checks a task layout's objects), then make the scene (which does)."""
    return make_scene(parse_problem(text, "x/bad.pddl", spec, domain), 0)


@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_problem_scene_builds(stem):
    p = load_problem(PROBLEMS / f"{stem}.pddl")
    scene = make_scene(p, 0)
    assert sorted(scene.names) == sorted(p.objects)
    assert scene.goal == p.scene_goal
    for o in scene.objects:
        assert o.category == p.objects[o.name]
        x, y = o.T_world_obj[:2, 3]
        # In front of the Panda at the origin, inside the cameras' view (three_mugs' bin_0 and the cluttered
        # scene's mug_3 sit out to y = 0.5, clear of the cabinet insertion's approach; their perceived clouds
        # still span their whole bounds).
        assert 0.25 < x < 0.75 and abs(y) < 0.5
    again = make_scene(p, 0)
    assert all(np.allclose(a.T_world_obj, b.T_world_obj) for a, b in zip(scene.objects, again.objects, strict=True))


def test_explicit_spec_instances_and_cabinet_for_mug():
    p = load_problem(PROBLEMS / "three_mugs.pddl")
    s0 = make_scene(p, 0)
    mugs0 = {o.name: o.instance.name for o in s0.objects if o.category == "mug"}
    assert len(set(mugs0.values())) == 3  # offsets 0, 3, 6 of the held-out mugs
    task = _spec_task(p.scene_spec, p.name, p.scene_goal, f"problem {p.path}")
    sets = task.test_instances()
    assert {k: v.name for k, v in sets[0].items() if k.startswith("mug")} == mugs0
    assert {k: v.name for k, v in sets[1].items() if k.startswith("mug")} != mugs0  # the seed picks the set
    assert "cabinet" not in sets[0]  # made for mug_2 when the layout is drawn
    cab = s0.object("cabinet").instance
    assert cab.name == f"cabinet_for_{s0.object('mug_2').instance.name}"
    assert s0.task == "three_mugs" and s0.meta["problem"].endswith("three_mugs.pddl")
    assert {v.name for k, v in task.demo_instances().items() if k.startswith("mug")} == {"mug_demo"}


def test_holding_goal_scene_and_backend_judge_the_goal():
    p = load_problem(PROBLEMS / "mug_picking.pddl")
    backend = make_backend(p, 0, settle_s=0.1)
    try:
        ok, details = check_scene_goal(backend.world, backend.robot, make_scene(p, 0))
        assert not ok and list(details) == ["holding mug"]  # the mug stands on the table
    finally:
        backend.world.close()


def test_objects_must_match_the_task_layout_when_the_scene_is_made(tch_spec, domain):
    """A spec naming a task is checked against it here, not by the parser (which does not know the tasks):
    the same messages, at the object's line of the problem file."""
    pattern = r":4: object not in the task TableClearHard; its objects: .*mug_0.* at 'mug_9'"
    with pytest.raises(PDDLError, match=pattern):
        _scene(
            GOOD.replace("mug_0 mug_1 - mug", "mug_9 mug_1 - mug").replace("mug_0 cabinet", "mug_9 cabinet"),
            tch_spec,
            domain,
        )
    with pytest.raises(PDDLError, match=r"object is a bin in the task TableClearHard, not a cabinet at 'bin'"):
        _scene(GOOD.replace("cabinet - cabinet\n    bin - bin", "cabinet bin - cabinet"), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":3: the task TableClearHard has objects the problem does not declare: bin"):
        _scene(GOOD.replace("    bin - bin)", ")").replace("(in mug_1 bin)", "(in mug_1 cabinet)"), tch_spec, domain)


def test_good_text_makes_the_task_scene_with_the_problem_goal(tch_spec, domain):
    scene = _scene(GOOD, tch_spec, domain)
    assert scene.goal == (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"))
    assert scene.meta["task_layout"] == "TableClearHard" and scene.meta["problem"] == "x/bad.pddl"
    demo = make_scene(parse_problem(GOOD, "x/bad.pddl", tch_spec, domain), 0, split="demo")
    assert demo.meta["split"] == "demo" != scene.meta["split"]


def test_an_unknown_task_layout_is_named_when_the_scene_is_made(tmp_path, domain):
    p = tmp_path / "s.scene.json"
    p.write_text('{"task": "MugStacking"}')
    problem = parse_problem(GOOD, "x/bad.pddl", SceneSpec.load(p), domain)  # parsing does not know the tasks
    with pytest.raises(UnknownNameError, match=r"unknown task in .*s\.scene\.json 'MugStacking'.*'TableClearHard'"):
        make_scene(problem, 0)
