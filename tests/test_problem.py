"""Problems: PDDL parsing with file:line errors, checked against the domain and the scene spec."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from nodtamp.errors import PDDLError
from nodtamp.planning.problem import load_problem, parse_problem
from nodtamp.planning.scene_spec import SceneSpec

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
    "bowls_and_mug_bin": (
        {"bowl_0": "bowl", "bowl_1": "bowl", "mug": "mug", "bin": "bin"},
        (("stacked", "bowl_0", "bowl_1"), ("in", "mug", "bin")),
    ),
    "bowls_and_mug_cabinet": (
        {"bowl_0": "bowl", "bowl_1": "bowl", "mug": "mug", "cabinet": "cabinet"},
        (("stacked", "bowl_0", "bowl_1"), ("in", "mug", "cabinet")),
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
def tch_spec():
    return SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")


def test_every_problem_file_is_shipped():
    # The suite of problems no demo shows has its own checks (tests/test_problem_suite.py).
    stems = {p.name.removesuffix(".pddl") for p in PROBLEMS.glob("*.pddl")}
    assert {s for s in stems if not s.startswith("suite_")} == set(SHIPPED)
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
    pattern = r"bad\.pddl:8: unknown predicate; valid predicates: handempty, holding, stacked, in, on.* at 'inside'"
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
    with pytest.raises(PDDLError, match=r":6: unknown object type for 'bin'; valid types: .*bin.*mug.* at 'cup'"):
        _parse(GOOD.replace("bin - bin", "bin - cup"), tch_spec, domain)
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


def test_an_unclosed_form_is_reported_where_it_opens(tch_spec, domain):
    """A '(' left open mid-file is closed by its parent's ')', so the end of the file only shows the outer
    (define ...) open; the error names the form whose next sibling starts at its column."""
    with pytest.raises(PDDLError, match=r"^x/bad\.pddl:3: unbalanced parentheses: this '\(' \(column 3\) is never "
                       r"closed; line 7 starts at column 3 while it is open at '\(:objects'") as e:
        _parse(GOOD.replace("bin - bin)", "bin - bin"), tch_spec, domain)
    assert e.value.line == 3 and e.value.token == "(:objects"
    with pytest.raises(PDDLError, match=r"^x/bad\.pddl:7: .*never closed.* at '\(:init'"):
        _parse(GOOD.replace("(:init (handempty))", "(:init (handempty)"), tch_spec, domain)


def test_objects_must_match_an_explicit_scene_spec(domain):
    three = SceneSpec.load(PROBLEMS / "three_mugs.scene.json")
    text = (PROBLEMS / "three_mugs.pddl").read_text()
    assert _parse(text, three, domain).objects["mug_2"] == "mug"
    where = r"scene spec .*three_mugs\.scene\.json"
    with pytest.raises(PDDLError, match=rf"object not in the {where}; its objects: .*mug_0.* at 'mug_9'"):
        _parse(text.replace("mug_0", "mug_9"), three, domain)
    with pytest.raises(PDDLError, match=rf"the {where} has objects the problem does not declare: mug_2"):
        _parse(text.replace(" mug_2", "").replace("(in mug_2 cabinet)", ""), three, domain)

