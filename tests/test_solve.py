"""solve(problem): the whole pipeline on the shipped problems (real PyBullet, OMPL, unified-planning, NDFs)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import nodtamp
from nodtamp.plan import Status
from nodtamp.solve import SolveSettings, solve
from nodtamp.tasks import make_backend

PROBLEMS = Path("problems")




@pytest.fixture(scope="module")
def library():
    from nodtamp.skills import SkillLibrary

    return SkillLibrary.from_domain("domains/tabletop")


class ObserveOnly:
    """A backend that offers only the protocol (observe / execute): planning must not need more."""

    def __init__(self, inner):
        self._inner = inner

    def observe(self):
        return self._inner.observe()

    def execute(self, steps):
        return self._inner.execute(steps)

    def close(self):
        self._inner.close()


def test_unreachable_goal_names_the_missing_predicate(tmp_path, library):
    text = (PROBLEMS / "table_clear_hard.pddl").read_text().replace("(in mug_1 bin)", "(on mug_1 bin)")
    (tmp_path / "p.pddl").write_text(text)
    shutil.copy(PROBLEMS / "table_clear_hard.scene.json", tmp_path / "p.scene.json")
    problem = nodtamp.load_problem(tmp_path / "p.pddl", domain="domains/tabletop")
    sol = solve(problem, seed=0, library=library, backend_factory=make_backend)
    try:
        assert sol.status is Status.NO_SKELETON
        assert sol.plan is None
        assert any("(on mug_1 bin)" in m for m in sol.messages)
        assert set(sol.timings) >= {"perception", "skeleton", "reasoning", "adaptation", "motion", "planning_total"}
        with pytest.raises(nodtamp.NodTampError, match="NO_SKELETON"):
            sol.execute()
    finally:
        sol.close()


# Seeds on which the shipped weights solve and execute each problem (found with `nodtamp eval`, see
# docs/RESULTS.md for the rates over 20 seeds); the test checks the whole pipeline end to end.
SOLVED_SEEDS = {
    "cluttered_bin_cabinet": 3,
    "mug_insertion": 0,
    "mug_picking": 2,
    "table_clear": 0,
    "table_clear_hard": 3,
    "three_mugs": 5,
    "tool_hang": 0,
}


@pytest.mark.parametrize("name", sorted(SOLVED_SEEDS))
def test_problem_solves_and_executes(name, library, tmp_path):
    problem = nodtamp.load_problem(PROBLEMS / f"{name}.pddl")
    seed = SOLVED_SEEDS[name]
    backend = ObserveOnly(make_backend(problem, seed))
    sol = solve(problem, seed=seed, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert len(sol.chosen_demos) == len(sol.skeleton) == len(sol.plan.steps)
        out = sol.execute()
        assert out.success, out.messages
        d = sol.to_dict(out)
        json.dumps(d)
        assert d["success"] is True and d["status"] == "SOLVED"
        assert [c["action"] for c in d["corrections_used"]] == sol.skeleton
        assert [c["label"] for c in d["corrections_used"]] == sol.chosen_demos
    finally:
        sol.close()


def test_table_clear_hard_pairs_handle_with_cabinet_and_rim_with_bin(library):
    """The reasoner's choice (not only success): every seed binds the handle grasp to the cabinet."""
    problem = nodtamp.load_problem(PROBLEMS / "table_clear_hard.pddl")
    settings = SolveSettings(max_skeletons=1)
    for seed in (0, 1):
        sol = solve(problem, seed=seed, library=library, settings=settings, backend_factory=make_backend)
        try:
            pairs = dict(zip(sol.skeleton, sol.chosen_demos, strict=True))
            assert pairs["pick mug_0"] == "mug_handle_pick"
            assert pairs["insert mug_0 cabinet"] == "mug_cabinet_insert"
            assert pairs["pick mug_1"] == "mug_rim_pick"
            assert pairs["place mug_1 bin"] == "mug_bin_place"
        finally:
            sol.close()


def test_a_pick_that_sweeps_into_a_mug_picked_later_gives_its_order_up_at_once(library):
    """Seed 0's first order picks mug_0 by the handle past mug_1: the sweep hits a mug the order picks
    later, so the other order (mug_1 first) is planned without trying the pick's next minima."""
    problem = nodtamp.load_problem(PROBLEMS / "table_clear_hard.pddl")
    sol = solve(problem, seed=0, library=library, backend_factory=make_backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert sol.skeleton[0] == "pick mug_1", sol.skeleton
        first = sol.messages[: next(i for i, m in enumerate(sol.messages) if m.startswith("skeleton 2"))]
        sweeps = [m for m in first if "sweep the arm into" in m]
        assert len(sweeps) == 1 and "mug_1" in sweeps[0], first
        assert not any("rank" in m for m in first), first
    finally:
        sol.close()


class HideObject(ObserveOnly):
    """A backend whose cameras do not see ``name`` (its segmentation id is in no frame)."""

    def __init__(self, inner, name):
        super().__init__(inner)
        self.name = name

    def observe(self):
        obs = self._inner.observe()
        return dataclasses.replace(obs, masks={**obs.masks, self.name: (-999,)})


def test_an_object_no_camera_sees_is_a_status_naming_it(library):
    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    sol = solve(problem, seed=2, library=library, backend=HideObject(make_backend(problem, 2), "mug"))
    try:
        assert sol.status is Status.NOT_VISIBLE and sol.plan is None
        assert "'mug' is not visible" in sol.messages[-1]
        assert sol.timings["perception"] > 0 and sol.to_dict()["status"] == "NOT_VISIBLE"
    finally:
        sol.close()


def test_an_object_out_of_sight_takes_its_cloud_seen_earlier(library):
    """A replan's ``prior_clouds``: an object no camera sees now (a mug stowed in a cabinet) is planned
    around with the cloud seen before, and only such an object."""
    from nodtamp.perception import segment_point_clouds

    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    backend = HideObject(make_backend(problem, 2), "mug")
    seen = segment_point_clouds(backend._inner.observe(), 2000)
    sol = solve(problem, seed=2, library=library, backend=backend, prior_clouds={"other": seen["mug"]})
    assert sol.status is Status.NOT_VISIBLE and "'mug' is not visible" in sol.messages[-1]
    sol = solve(problem, seed=2, library=library, backend=backend, prior_clouds=seen)
    try:
        assert sol.status is Status.SOLVED and sol.skeleton == ["pick mug"], sol.messages
        assert sol.closed_loop is not None
    finally:
        sol.close()


def test_a_believed_cloud_is_planned_on_instead_of_the_one_seen(library):
    """A replan's ``believed_clouds``: the plan adapts to the cloud it is given for an object (a held object
    as the plan carries it), not to what the cameras see of it."""
    from nodtamp.perception import segment_point_clouds

    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    backend = make_backend(problem, 2)
    seen = segment_point_clouds(backend.observe(), 2000)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.03, 0.0)
    shifted = {"mug": seen["mug"].moved(T)}
    grasps = []
    for believed in (None, shifted):
        sol = solve(problem, seed=2, library=library, backend=backend, believed_clouds=believed)
        assert sol.status is Status.SOLVED, sol.messages
        grasps.append(np.asarray(sol.plan.steps[0].adapted.T_world_ee)[-1, :3, 3])
    backend.close()
    np.testing.assert_allclose(grasps[1] - grasps[0], (0.0, 0.03, 0.0), atol=0.006)


def test_solve_needs_a_backend_or_a_factory(library):
    with pytest.raises(nodtamp.NodTampError, match="backend_factory"):
        solve(PROBLEMS / "mug_picking.pddl", library=library)


def test_ours_paper_runs_with_every_correction_off(library):
    """The paper's method alone: the same pipeline, every correction off, and no step reports one taken."""
    from nodtamp.methods import METHODS
    from nodtamp.skills import Corrections
    from nodtamp.solve import FAST_ADAPT, _adapt_settings

    off = _adapt_settings(METHODS["ours-paper"], SolveSettings(), seed=0)
    assert off.corrections == Corrections.off()
    assert _adapt_settings(METHODS["ours"], SolveSettings(), seed=0).corrections != off.corrections
    # The full SE(3) search gets its own starts and iterations; the upright (yaw-only) search keeps solve's.
    assert (off.n_starts, off.iters) == (FAST_ADAPT.n_starts_se3, FAST_ADAPT.iters_se3)
    ours = _adapt_settings(METHODS["ours"], SolveSettings(), seed=0)
    assert (ours.n_starts, ours.iters) == (FAST_ADAPT.n_starts, FAST_ADAPT.iters)
    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    sol = solve(problem, seed=2, method="ours-paper", library=library, backend_factory=make_backend)
    try:
        assert sol.method.name == "ours-paper" and sol.skeleton == ["pick mug"], sol.messages
        used = sol.to_dict()["corrections_used"]
        assert [u["action"] for u in used] == [s.action for s in sol.plan.steps]
        assert not any(c["taken"] for u in used for c in u["corrections"].values())
    finally:
        sol.close()
