"""OMPL RRT-Connect over plain callables (nodtamp.planning.motion.rrt): a 2-D wall with a gap, no simulator."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from nodtamp.planning.motion import rrt
from nodtamp.planning.motion.rrt import RRTOutcome, rrt_connect

LOWER, UPPER = np.array([0.0, 0.0]), np.array([1.0, 1.0])


def wall_with_gap(q) -> bool:
    """Free unless in the wall x in [0.45, 0.55], which has a gap at y in [0.8, 0.9]."""
    x, y = q
    return not (0.45 <= x <= 0.55 and not 0.8 <= y <= 0.9)


def dense_valid(path: np.ndarray, step: float = 0.005) -> bool:
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        if not all(wall_with_gap(a + (i / n) * (b - a)) for i in range(n + 1)):
            return False
    return True


def plan(**kwargs):
    args = dict(resolution=0.01, timeout_s=2.0, seed=3)
    args.update(kwargs)
    path_valid = args.pop("path_valid", dense_valid)
    goals = args.pop("goals", np.array([[0.9, 0.1]]))
    return rrt_connect(wall_with_gap, path_valid, np.array([0.1, 0.1]), goals, LOWER, UPPER, **args)


def test_the_planner_knows_no_simulator():
    imported = set()
    for node in ast.walk(ast.parse(Path(rrt.__file__).read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    assert not any(m.startswith(("nodtamp", "pybullet")) for m in imported), imported


def test_a_path_through_the_gap_with_exact_ends():
    res = plan()
    assert res.solved and res.outcome is RRTOutcome.SOLVED and res.goal_index == 0, res
    np.testing.assert_array_equal(res.path[0], [0.1, 0.1])
    np.testing.assert_array_equal(res.path[-1], [0.9, 0.1])
    assert np.all(res.path >= LOWER) and np.all(res.path <= UPPER)
    assert dense_valid(res.path)
    assert res.message.startswith("RRTConnect, ") and "smoothed" in res.message and res.n_rejected == 0
    assert list(res.timings) == ["solve_s", "simplify_s", "check_s"]
    raw = plan(simplify=False)
    assert raw.solved and raw.message == f"RRTConnect, {len(raw.path)} waypoints"
    assert list(raw.timings) == ["solve_s", "check_s"]


def test_seeded_queries_repeat():
    first, again, other = plan(seed=5), plan(seed=5), plan(seed=6)
    np.testing.assert_array_equal(first.path, again.path)
    assert first.solved and other.solved


def test_several_goals_report_the_one_reached():
    goals = np.array([[0.9, 0.1], [0.1, 0.9]])
    res = plan(goals=goals)
    assert res.solved
    np.testing.assert_array_equal(res.path[-1], goals[res.goal_index])


def test_the_re_check_falls_back_to_less_simplified_paths_then_fails():
    calls: list[int] = []

    def reject_first(path: np.ndarray) -> bool:
        calls.append(len(path))
        return len(calls) > 1

    res = plan(path_valid=reject_first)
    assert res.solved and res.n_rejected == 1 and "(shortcut)" in res.message and len(calls) == 2
    res = plan(path_valid=lambda path: False)
    assert res.outcome is RRTOutcome.RECHECK_FAILED and not res.solved and res.path.shape == (0, 2)


def test_no_path_when_the_goal_is_walled_in():
    def closed(q) -> bool:
        return not 0.45 <= q[0] <= 0.55

    res = rrt_connect(
        closed,
        dense_valid,
        np.array([0.1, 0.5]),
        np.array([[0.9, 0.5]]),
        LOWER,
        UPPER,
        resolution=0.01,
        timeout_s=0.2,
        seed=0,
    )
    assert res.outcome is RRTOutcome.NO_PATH and res.path.shape == (0, 2) and res.goal_index == -1
    assert res.ompl_status and list(res.timings) == ["solve_s"]
