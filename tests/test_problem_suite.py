"""The problem suite no demo shows (problems/suite_*): every problem loads, names the objects and goal it
says, is listed in problems/README.md and draws layouts for development seeds 0..4."""

from __future__ import annotations

from pathlib import Path

import pytest

import nodtamp
from nodtamp.tasks import make_scene

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"

# stem -> (objects by category, goal atoms)
SUITE = {
    "suite_four_mugs": (
        {"mug": 4, "bin": 2, "cabinet": 1},
        (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1"), ("in", "mug_2", "cabinet"), ("in", "mug_3", "bin_1")),
    ),
    "suite_distractors": (
        {"mug": 5, "bin": 2, "cabinet": 1},
        (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1"), ("in", "mug_2", "cabinet")),
    ),
    "suite_mirrored": ({"mug": 2, "bin": 1, "cabinet": 1}, (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"))),
    "suite_three_mugs_mirrored": (
        {"mug": 3, "bin": 2, "cabinet": 1},
        (("in", "mug_0", "bin_0"), ("in", "mug_1", "bin_1"), ("in", "mug_2", "cabinet")),
    ),
    "suite_any_heading": ({"mug": 2, "bin": 1, "cabinet": 1}, (("in", "mug_0", "cabinet"), ("in", "mug_1", "bin"))),
    "suite_goal_order": (
        {"mug": 3, "bin": 2, "cabinet": 1},
        (("in", "mug_2", "cabinet"), ("in", "mug_1", "bin_1"), ("in", "mug_0", "bin_0")),
    ),
    "suite_blocked_opening": (
        {"mug": 2, "bin": 1, "cabinet": 1}, (("in", "mug_0", "cabinet"), ("in", "blocker", "bin"))
    ),
    "suite_unreachable_relation": (
        {"mug": 2, "bin": 1, "cabinet": 1}, (("in", "mug_0", "cabinet"), ("on", "mug_1", "bin"))
    ),
    "suite_unreachable_far_bin": ({"mug": 1, "bin": 1}, (("in", "mug", "bin"),)),
}
# Layouts cheap enough to draw for all five seeds in the quick suite (the rest: make test-slow).
QUICK = ("suite_blocked_opening", "suite_unreachable_far_bin")


def test_the_suite_is_shipped_and_listed():
    assert len(SUITE) >= 8
    assert {p.name.removesuffix(".pddl") for p in PROBLEMS.glob("suite_*.pddl")} == set(SUITE)
    readme = (PROBLEMS / "README.md").read_text()
    for stem, (objects, goal) in SUITE.items():
        p = nodtamp.load_problem(PROBLEMS / f"{stem}.pddl")
        counts: dict[str, int] = {}
        for cat in p.objects.values():
            counts[cat] = counts.get(cat, 0) + 1
        assert p.name == stem and counts == objects and p.goal == goal, stem
        assert f"| `{stem}` |" in readme, stem


def _draw(stem: str) -> None:
    p = nodtamp.load_problem(PROBLEMS / f"{stem}.pddl")
    for seed in range(5):
        scene = make_scene(p, seed)
        assert sorted(scene.names) == sorted(p.objects) and scene.goal == p.scene_goal
        rej = scene.meta["layout_rejections"]
        assert sum(rej[k] for k in ("footprint", "reach", "approach", "other")) == rej["tries"] - 1


@pytest.mark.parametrize("stem", QUICK)
def test_quick_suite_layouts_draw_for_seeds_0_to_4(stem):
    _draw(stem)


@pytest.mark.slow  # IK reach checks over up to 8 objects: 10-100 s a problem on two cores (make test-slow)
@pytest.mark.parametrize("stem", sorted(set(SUITE) - set(QUICK)))
def test_suite_layouts_draw_for_seeds_0_to_4(stem):
    _draw(stem)


def test_far_bin_layouts_skip_the_reach_check_and_sit_beyond_reach():
    p = nodtamp.load_problem(PROBLEMS / "suite_unreachable_far_bin.pddl")
    assert p.scene_spec.reach == ()
    scene = make_scene(p, 0)
    x, y = scene.object("bin").T_world_obj[:2, 3]
    assert (x * x + y * y) ** 0.5 > 0.86  # the Panda reaches about 0.855 m
