"""Problems: PDDL parsing with file:line errors, scene specs, seeded scenes of every shipped problem."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError, PDDLError
from nodtamp.planning.domain import load_domain
from nodtamp.planning.problem import SceneSpec, load_problem, parse_problem

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
DOMAIN_DIR = ROOT / "domains" / "tabletop"

SHIPPED = {
    "mug_picking": ({"mug": "mug"}, (("holding", "mug"),)),
    "mug_insertion": ({"mug": "mug", "cabinet": "cabinet"}, (("in", "mug", "cabinet"),)),
    "table_clear": (
        {"mug_0": "mug", "mug_1": "mug", "bin_0": "bin", "bin_1": "bin"},
        (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1")),
    ),
    "table_clear_hard": (
        {"mug_0": "mug", "mug_1": "mug", "cabinet": "cabinet", "bin": "bin"},
        (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin")),
    ),
    "tool_hang": (
        {"stand": "stand", "frame": "frame", "tool": "tool"},
        (("in", "frame", "stand"), ("on", "tool", "frame")),
    ),
    "tool_hang_stage1": (
        {"stand": "stand", "frame": "frame", "tool": "tool"},
        (("in", "frame", "stand"),),
    ),
    "three_mugs": (
        {"mug_0": "mug", "mug_1": "mug", "mug_2": "mug", "bin_0": "bin", "bin_1": "bin", "cabinet": "cabinet"},
        (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1"), ("in", "mug_2", "cabinet")),
    ),
    "cluttered_bin_cabinet": (
        {"mug_0": "mug", "mug_1": "mug", "mug_2": "mug", "mug_3": "mug", "cabinet": "cabinet", "bin": "bin"},
        (("in", "mug_0", "bin"), ("in", "mug_1", "cabinet")),
    ),
}


@pytest.fixture(scope="module")
def domain():
    return load_domain(DOMAIN_DIR)


@pytest.fixture(scope="module")
def tch_spec():
    return SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")


def test_every_problem_file_is_shipped():
    assert {p.name.removesuffix(".pddl") for p in PROBLEMS.glob("*.pddl")} == set(SHIPPED)
    for stem in SHIPPED:
        assert (PROBLEMS / f"{stem}.scene.json").exists()


@pytest.mark.parametrize("stem", sorted(SHIPPED))
def test_shipped_problem_loads(stem):
    p = load_problem(PROBLEMS / f"{stem}.pddl")
    objects, goal = SHIPPED[stem]
    assert p.name == stem and dict(p.objects) == objects and p.goal == goal
    assert p.init == (("handempty",),)
    assert Path(p.domain_dir).resolve() == DOMAIN_DIR
    assert p.domain.name == "tabletop"


@pytest.mark.parametrize("stem", sorted(SHIPPED))
def test_shipped_problem_scene_builds(stem):
    p = load_problem(PROBLEMS / f"{stem}.pddl")
    scene = p.make_scene(0)
    assert sorted(scene.names) == sorted(p.objects)
    assert scene.goal == p.scene_goal
    for o in scene.objects:
        assert o.category == p.objects[o.name]
        x, y = o.T_world_obj[:2, 3]
        # In front of the Panda at the origin, inside the cameras' view (three_mugs' bin_0 and the cluttered
        # scene's mug_3 sit out to y = 0.5, clear of the cabinet insertion's approach; their perceived clouds
        # still span their whole bounds).
        assert 0.25 < x < 0.75 and abs(y) < 0.5
    again = p.make_scene(0)
    assert all(np.allclose(a.T_world_obj, b.T_world_obj) for a, b in zip(scene.objects, again.objects, strict=True))


def test_explicit_spec_instances_and_cabinet_for_mug():
    from nodtamp.planning.problem import _spec_task

    p = load_problem(PROBLEMS / "three_mugs.pddl")
    s0 = p.make_scene(0)
    mugs0 = {o.name: o.instance.name for o in s0.objects if o.category == "mug"}
    assert len(set(mugs0.values())) == 3  # offsets 0, 3, 6 of the held-out mugs
    task = _spec_task(p)
    sets = task.test_instances()
    assert {k: v.name for k, v in sets[0].items() if k.startswith("mug")} == mugs0
    assert {k: v.name for k, v in sets[1].items() if k.startswith("mug")} != mugs0  # the seed picks the set
    assert "cabinet" not in sets[0]  # made for mug_2 when the layout is drawn
    cab = s0.object("cabinet").instance
    assert cab.name == f"cabinet_for_{s0.object('mug_2').instance.name}"
    assert s0.task == "three_mugs" and s0.meta["problem"].endswith("three_mugs.pddl")
    assert {v.name for k, v in task.demo_instances().items() if k.startswith("mug")} == {"mug_demo"}


def test_holding_goal_scene_and_backend_judge_the_goal():
    from nodtamp.tasks.task import check_scene_goal

    p = load_problem(PROBLEMS / "mug_picking.pddl")
    backend = p.make_backend(0, settle_s=0.1)
    try:
        ok, details = check_scene_goal(backend.world, backend.robot, p.make_scene(0))
        assert not ok and list(details) == ["holding mug"]  # the mug stands on the table
    finally:
        backend.world.close()


def test_shipped_problems_are_standard_pddl():
    """unified-planning's own reader accepts domain.pddl with each problem (other tools can use them)."""
    from unified_planning.environment import Environment
    from unified_planning.io import PDDLReader

    env = Environment()
    env.error_used_name = False
    env.credits_stream = None
    for stem in SHIPPED:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            up = PDDLReader(env).parse_problem(str(DOMAIN_DIR / "domain.pddl"), str(PROBLEMS / f"{stem}.pddl"))
        assert len(up.goals) >= 1 and {o.name for o in up.all_objects} >= set(SHIPPED[stem][0])


def test_import_nodtamp_is_light_and_exports_load_problem():
    code = (
        "import sys, nodtamp; assert 'unified_planning' not in sys.modules and 'torch' not in sys.modules; "
        "f = nodtamp.load_problem; assert f.__module__ == 'nodtamp.planning.problem'; "
        "import nodtamp.planning; assert 'unified_planning' not in sys.modules and 'torch' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


# ------------------------------------------------------------------------------------------------ errors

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


def _parse(text, spec, domain):
    return parse_problem(text, "x/bad.pddl", spec, domain)


def test_good_text_parses(tch_spec, domain):
    p = _parse(GOOD, tch_spec, domain)
    assert p.goal == (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"))


def test_unbalanced_parentheses_give_file_line_and_token(tch_spec, domain):
    with pytest.raises(PDDLError, match=r"^x/bad\.pddl:1: unbalanced parentheses.* at '\(define'") as e:
        _parse(GOOD.rstrip()[:-1], tch_spec, domain)
    assert e.value.line == 1 and e.value.path == "x/bad.pddl"
    with pytest.raises(PDDLError, match=r"^x/bad\.pddl:9: unbalanced parentheses: '\)' without .* at '\)'"):
        _parse(GOOD.replace("(in mug_1 bin))))", "(in mug_1 bin)))))"), tch_spec, domain)


def test_unknown_object_lists_valid_objects(tch_spec, domain):
    bad = GOOD.replace("(in mug_1 bin)", "(in mug_7 bin)")
    pattern = r"bad\.pddl:9: unknown object; valid objects: bin, cabinet, .*mug_0, mug_1.* at 'mug_7'"
    with pytest.raises(PDDLError, match=pattern) as e:
        _parse(bad, tch_spec, domain)
    assert e.value.token == "mug_7" and e.value.line == 9


def test_unknown_predicate_lists_valid_predicates(tch_spec, domain):
    bad = GOOD.replace("(in mug_0 cabinet)", "(inside mug_0 cabinet)")
    pattern = r"bad\.pddl:8: unknown predicate; valid predicates: handempty, holding, in, on.* at 'inside'"
    with pytest.raises(PDDLError, match=pattern):
        _parse(bad, tch_spec, domain)


def test_wrong_arity_and_type_mismatch(tch_spec, domain):
    with pytest.raises(PDDLError, match=r":9: predicate 'in' takes 2 argument\(s\).*got 1 at 'in'"):
        _parse(GOOD.replace("(in mug_1 bin)", "(in mug_1)"), tch_spec, domain)
    pattern = r":8: 'g_mug_0' is a mug-grasp; argument \?t of 'in' must be a item at 'g_mug_0'"
    with pytest.raises(PDDLError, match=pattern):
        _parse(GOOD.replace("(in mug_0 cabinet)", "(in mug_0 g_mug_0)"), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":7: 'bin' is a bin; argument \?g of 'holding' must be a grasp at 'bin'"):
        _parse(GOOD.replace("(:init (handempty))", "(:init (holding mug_0 bin))"), tch_spec, domain)


def test_unknown_type_section_and_goal_forms(tch_spec, domain):
    with pytest.raises(PDDLError, match=r":6: unknown object type for 'bin'; valid types: .*bin.*mug.* at 'bowl'"):
        _parse(GOOD.replace("bin - bin", "bin - bowl"), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":7: unknown problem section; valid sections: .* at ':init-state'"):
        _parse(GOOD.replace("(:init", "(:init-state"), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":8: goals are a conjunction of positive atoms.* at 'or'"):
        _parse(GOOD.replace("(and (in mug_0 cabinet)", "(or (in mug_0 cabinet)"), tch_spec, domain)
    with pytest.raises(PDDLError, match="missing section"):
        _parse(GOOD.replace("(:init (handempty))", ""), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":1: problem is for another domain.* at 'kitchen'"):
        text = GOOD.replace("(:domain tabletop)", "(:domain kitchen)").replace("(problem p)\n", "(problem p)")
        _parse(text, tch_spec, domain)


def test_exists_goal_over_grasps(tch_spec, domain):
    p = _parse(GOOD.replace("(in mug_1 bin)", "(exists (?g - mug-grasp) (holding mug_1 ?g))"), tch_spec, domain)
    assert p.goal[1] == ("holding", "mug_1") and p.scene_goal[1] == ("holding", "mug_1")
    with pytest.raises(PDDLError, match="goal variables range over grasp symbols.* at 'mug'"):
        _parse(GOOD.replace("(in mug_1 bin)", "(exists (?m - mug) (in ?m bin))"), tch_spec, domain)


def test_objects_must_match_the_scene_spec(tch_spec, domain):
    pattern = r":4: object not in the task TableClearHard; its objects: .*mug_0.* at 'mug_9'"
    with pytest.raises(PDDLError, match=pattern):
        _parse(GOOD.replace("mug_0 mug_1 - mug", "mug_9 mug_1 - mug").replace("mug_0 cabinet", "mug_9 cabinet"),
               tch_spec, domain)
    with pytest.raises(PDDLError, match=r"object is a bin in the task TableClearHard, not a cabinet at 'bin'"):
        _parse(GOOD.replace("cabinet - cabinet\n    bin - bin", "cabinet bin - cabinet"), tch_spec, domain)
    with pytest.raises(PDDLError, match=r":3: the task TableClearHard has objects the problem does not declare: bin"):
        _parse(GOOD.replace("    bin - bin)", ")").replace("(in mug_1 bin)", "(in mug_1 cabinet)"), tch_spec, domain)


def test_scene_spec_errors_name_the_file_and_key(tmp_path):
    d = json.loads((PROBLEMS / "three_mugs.scene.json").read_text())
    d["objects"][0]["instance"] = {"for_mug": "bin_0"}
    p = tmp_path / "s.scene.json"
    p.write_text(json.dumps(d, indent=1))
    with pytest.raises(PDDLError, match=r"s\.scene\.json:\d+: for_mug of 'cabinet' must name a mug.* at 'bin_0'"):
        SceneSpec.load(p)
    d = json.loads((PROBLEMS / "three_mugs.scene.json").read_text())
    d["objects"][1]["colour"] = "red"
    p.write_text(json.dumps(d, indent=1))
    with pytest.raises(PDDLError, match=r"unknown key of object 'bin_0'; valid keys: .* at 'colour'"):
        SceneSpec.load(p)
    p.write_text('{"task": "TableClearHard",\n "split": "tset"}')
    with pytest.raises(PDDLError, match=r"s\.scene\.json:2: split must be 'test' or 'demo' at 'tset'"):
        SceneSpec.load(p)
    p.write_text('{"task": "TableClearHard",,}')
    with pytest.raises(PDDLError, match=r"s\.scene\.json:1: invalid JSON"):
        SceneSpec.load(p)
    with pytest.raises(InvalidInputError, match="scene spec"):
        load_problem(PROBLEMS / "table_clear.pddl", scene_spec=tmp_path / "missing.scene.json")
