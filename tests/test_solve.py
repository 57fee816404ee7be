"""solve(problem): the whole pipeline on the shipped problems (real PyBullet, OMPL, unified-planning, NDFs)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import nodtamp
from nodtamp.errors import UnknownNameError
from nodtamp.solve import METHODS, Method, SolveSettings, Status, solve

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
    sol = solve(problem, seed=0, library=library)
    try:
        assert sol.status is Status.NO_SKELETON
        assert sol.plan is None
        assert any("(on mug_1 bin)" in m for m in sol.messages)
        assert set(sol.timings) >= {"perception", "skeleton", "reasoning", "adaptation", "motion", "planning_total"}
        with pytest.raises(nodtamp.NodTampError, match="NO_SKELETON"):
            sol.execute()
    finally:
        sol.close()


def test_methods_are_named():
    assert set(METHODS) == {"ours", "o-sr", "o-mp", "nsc", "ndf+", "mimicgen+"}
    with pytest.raises(UnknownNameError, match="valid choices"):
        solve(PROBLEMS / "mug_picking.pddl", method="oracle")
    with pytest.raises(UnknownNameError, match="ucs"):
        Method("x", reasoning="greedy")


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
    backend = ObserveOnly(problem.make_backend(seed))
    sol = solve(problem, seed=seed, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert len(sol.chosen_demos) == len(sol.skeleton) == len(sol.plan.steps)
        out = sol.execute()
        assert out.success, out.messages
        d = sol.to_dict(out)
        json.dumps(d)
        assert d["success"] is True and d["status"] == "SOLVED"
    finally:
        sol.close()


def test_table_clear_hard_pairs_handle_with_cabinet_and_rim_with_bin(library):
    """The reasoner's choice (not only success): every seed binds the handle grasp to the cabinet."""
    problem = nodtamp.load_problem(PROBLEMS / "table_clear_hard.pddl")
    settings = SolveSettings(max_skeletons=1)
    for seed in (0, 1):
        sol = solve(problem, seed=seed, library=library, settings=settings)
        try:
            pairs = dict(zip(sol.skeleton, sol.chosen_demos, strict=True))
            assert pairs["pick mug_0"] == "mug_handle_pick"
            assert pairs["insert mug_0 cabinet"] == "mug_cabinet_insert"
            assert pairs["pick mug_1"] == "mug_rim_pick"
            assert pairs["place mug_1 bin"] == "mug_bin_place"
        finally:
            sol.close()


def test_held_pre_poses_back_off_along_the_demo_motion_before_the_tcp_axis():
    """A frame stood up in its stand is held with a horizontal TCP axis: every pre-pose along the (vertical)
    insertion comes before the TCP-axis ones, and a noisy adapted first pose does not tilt the line."""
    from types import SimpleNamespace

    from nodtamp.geometry import make_pose
    from nodtamp.solve import _demo_direction, _pre_poses

    R_side = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # TCP z along world +x
    demo_q = np.stack([make_pose(None, [0.6, 0.0, 0.2 - 0.001 * i]) for i in range(18)])
    adapted_q = demo_q.copy()
    adapted_q[:, :3, 3] += [0.1, 0.05, 0.0]
    adapted_q[0, :3, 3] += [0.004, 0.0, 0.0]  # the field's few mm on the first pose
    ee = np.stack([make_pose(R_side, T[:3, 3]) for T in adapted_q])
    a = SimpleNamespace(skill=SimpleNamespace(T_world_query=demo_q), T_world_query=adapted_q, T_world_ee=ee)
    d = _demo_direction(a)
    np.testing.assert_allclose(d / np.linalg.norm(d), [0.0, 0.0, 1.0], atol=1e-9)
    pres = _pre_poses(ee, 0.08, pick=False, direction=d)
    up = [np.allclose(T[:3, 3][:2], ee[0][:3, 3][:2]) for T in pres]
    n_up = up.index(False)
    assert n_up >= 5 and not any(up[n_up:])  # the TCP-axis back-offs are last
    assert all(T[2, 3] > ee[0][2, 3] for T in pres[:n_up])


def test_set_point_sweep_names_the_neighbour_in_the_way_and_leaves_out_the_target():
    """The TCP moved 20 cm sideways through a box seen as a cloud: the swept joint path (tracked by IK, as
    the controller will) hits it; with the box as the skill's target (ignored), or moved away, it is free."""
    from nodtamp.perception import PointCloud
    from nodtamp.planning.motion import PlanningScene
    from nodtamp.sim import HOME_JOINTS
    from nodtamp.sim.kinematics import PandaKinematics
    from nodtamp.solve import SWEEP_FAILURE, _follow_ik, _line, _sweep_collisions, _sweep_message

    kin = PandaKinematics()
    T0 = kin.fk(HOME_JOINTS)
    T1 = T0.copy()
    T1[1, 3] += 0.2
    path: list = []
    assert _follow_ik(kin, HOME_JOINTS, _line(T0, T1), path) is not None and len(path) >= 10
    rng = np.random.default_rng(0)
    mid = (T0[:3, 3] + T1[:3, 3]) / 2
    box = (mid + rng.uniform(-0.03, 0.03, (2000, 3))).astype(np.float32)
    far = box + np.float32([0.0, 0.0, 0.4])
    with PlanningScene([PointCloud("box", "bin", box)]) as scene:
        hits = _sweep_collisions(scene, path, ("table",))
        assert hits and all(h.b == "box" for h in hits)
        assert _sweep_message(hits).startswith(SWEEP_FAILURE) and "box" in _sweep_message(hits)
        assert _sweep_collisions(scene, path, ("box", "table")) == ()
    with PlanningScene([PointCloud("box", "bin", far)]) as scene:
        assert _sweep_collisions(scene, path, ("table",)) == ()
