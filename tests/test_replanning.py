"""Closed-loop execution: the observed problem a replan plans, and end to end (real PyBullet) a pick whose
fingers never close, a mug that slid in the hand and a mug knocked out of the cabinet, each seen and
replanned; a frame that slid in the hand and a stand nudged with its frame, each seen and the placement
after it moved."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

import nodtamp
from nodtamp.backend import EESetpoints, GripperCommand, JointPath
from nodtamp.errors import UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix
from nodtamp.plan import Plan, PlanStep, Status
from nodtamp.planning.replanning import goal_holds, observed_problem, retargeted
from nodtamp.planning.skeleton import SkeletonGenerator
from nodtamp.solve import solve
from nodtamp.tasks import make_backend

PROBLEMS = Path("problems")


class Protocol:
    """Only the backend protocol (observe / execute) over a real backend, recording every execute call."""

    def __init__(self, inner):
        self._inner, self.calls = inner, []

    def observe(self):
        return self._inner.observe()

    def execute(self, steps, **kwargs):
        self.calls.append(list(steps))
        return self._inner.execute(self.perturb(list(steps)), **kwargs)

    def perturb(self, steps):
        return steps

    def close(self):
        self._inner.close()


class MissedGrasp(Protocol):
    """The first close of the fingers never happens (the command is dropped): the arm lifts with open
    fingers and the object stays on the table."""

    dropped = 0

    def perturb(self, steps):
        close = [i for i, s in enumerate(steps) if isinstance(s, GripperCommand) and s.close]
        if close and not self.dropped:
            del steps[close[0]]
            self.dropped = 1
        return steps


class KnockedOut(Protocol):
    """Right after the ``nth`` execute call, ``name`` is put back where it stood at the start
    (ground-truth test code: the PyBullet world's own API), as if knocked out of its target."""

    def __init__(self, inner, name, nth):
        super().__init__(inner)
        self.name, self.nth = name, nth
        self.T_start = inner.world.get_pose(name)

    def execute(self, steps, **kwargs):
        out = super().execute(steps, **kwargs)
        if len(self.calls) == self.nth:
            self._inner.world.set_pose(self.name, self.T_start)
        return out


class SlidInHand(Protocol):
    """Right after the first execute call (the pick), the held object slides by ``slide_m`` (3,) in the
    TCP frame between the fingers (ground-truth test code: the grasp aid let go, the object moved with the
    PyBullet world's own API; the still closed fingers hold it there and the aid takes it again)."""

    def __init__(self, inner, name, slide_m):
        super().__init__(inner)
        self.name, self.slide_m = name, np.asarray(slide_m, dtype=float)

    def execute(self, steps, **kwargs):
        out = super().execute(steps, **kwargs)
        if len(self.calls) == 1:
            self._inner.grasp.release()
            T_world_ee = self._inner.robot.T_world_ee()
            T = self._inner.world.get_pose(self.name)
            T[:3, 3] += T_world_ee[:3, :3] @ self.slide_m
            self._inner.world.set_pose(self.name, T)
        return out


class MovedTogether(Protocol):
    """Right after the ``nth`` execute call, the objects ``names`` are moved together by ``T`` (4, 4, world;
    ground-truth test code: the PyBullet world's own API), as if the stand with the frame in it was
    nudged."""

    def __init__(self, inner, names, nth, T):
        super().__init__(inner)
        self.names, self.nth, self.T = names, nth, np.asarray(T, dtype=float)

    def execute(self, steps, **kwargs):
        out = super().execute(steps, **kwargs)
        if len(self.calls) == self.nth:
            for name in self.names:
                self._inner.world.set_pose(name, self.T @ self._inner.world.get_pose(name))
        return out


@pytest.fixture(scope="module")
def library():
    from nodtamp.skills import SkillLibrary

    return SkillLibrary.from_domain("domains/tabletop")


def test_the_observed_problem_keeps_what_was_seen_and_the_hand():
    problem = nodtamp.load_problem(PROBLEMS / "table_clear_hard.pddl")
    facts = [("in", "mug_0", "cabinet"), ("holding", "mug_1", "g_mug_1")]
    holding = observed_problem(problem, facts, ("mug_1", "g_mug_1"))
    assert holding.init == (("in", "mug_0", "cabinet"), ("holding", "mug_1", "g_mug_1"))
    assert holding.goal == (("in", "mug_1", "bin"),) and holding.objects == problem.objects
    assert problem.init == (("handempty",),)  # the parsed problem is left as it was
    # The skeleton search plans from the observed state: the held mug goes straight into the bin.
    gen = SkeletonGenerator(holding.domain, holding, planner="fast-downward")
    assert [str(a) for a in gen.next().actions] == ["place mug_1 bin"]
    dropped = observed_problem(problem, facts, None)  # the mug fell: the hand is empty, pick it again
    assert dropped.init == (("in", "mug_0", "cabinet"), ("handempty",))
    gen = SkeletonGenerator(dropped.domain, dropped, planner="fast-downward")
    assert [str(a) for a in gen.next().actions] == ["pick mug_1", "place mug_1 bin"]
    assert goal_holds(("holding", "mug"), [("holding", "mug", "g_mug_0")])
    assert not goal_holds(("in", "mug_1", "bin"), facts)


def test_a_retargeted_placement_carries_the_object_held_off_along_the_planned_path():
    rng = np.random.default_rng(0)

    def pose(rotvec, t):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = axis_angle_to_matrix(np.asarray(rotvec, dtype=float)), t
        return T

    T_ee_obj = pose((0.0, 0.0, 0.3), (0.0, 0.01, 0.05))  # where the plan holds the object
    T_world_ee_now = pose((np.pi, 0.0, 0.2), (0.5, 0.0, 0.3))
    T_corr = pose((0.0, 0.02, 0.0), (0.0, 0.004, 0.001))  # the object, seen in the hand, is off by it (world)
    T_ee_obj_seen = np.linalg.inv(T_world_ee_now) @ T_corr @ T_world_ee_now @ T_ee_obj
    D = np.linalg.inv(T_world_ee_now) @ np.linalg.inv(T_corr) @ T_world_ee_now
    poses = np.stack([pose(rng.normal(size=3) * 0.1, (0.6, 0.1 * k, 0.2)) for k in range(5)])
    close, path = GripperCommand(False), JointPath(np.zeros((3, 7)))
    steps = (
        PlanStep("pick o", "p", None, (close,)),
        PlanStep("insert o t", "i", None, (path, EESetpoints(poses), close)),
    )
    plan = Plan(None, None, steps)
    moved = retargeted(plan, 1, D)
    assert moved.steps[0] is steps[0] and plan.steps[1].commands[1].T_world_ee.shape == (5, 4, 4)
    j, sp, g = moved.steps[1].commands
    assert j is path and g is close  # the joint path and the gripper stand
    # Held where it is seen, the object follows the planned path.
    np.testing.assert_allclose(sp.T_world_ee @ T_ee_obj_seen, poses @ T_ee_obj, atol=1e-9)
    # A target that stands at T_corr @ its planned pose: the whole placement moves with it (world side).
    T_world_target = pose((0.0, 0.0, 0.5), (0.6, 0.0, 0.1))
    _, sp, _ = retargeted(plan, 1, T_corr, side="world").steps[1].commands
    np.testing.assert_allclose(
        np.linalg.inv(T_corr @ T_world_target) @ sp.T_world_ee, np.linalg.inv(T_world_target) @ poses, atol=1e-9
    )
    with pytest.raises(UnknownNameError, match="side"):
        retargeted(plan, 1, D, side="target")


def test_a_missed_grasp_is_seen_and_replanned(library):
    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    backend = MissedGrasp(make_backend(problem, 2))
    sol = solve(problem, seed=2, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        t0 = time.perf_counter()
        out = sol.execute(replan=2)
        print(f"closed-loop execution with one replan: {time.perf_counter() - t0:.1f} s")
        assert backend.dropped == 1
        assert out.success, out.messages  # judged by the simulator's goal check
        replans = out.info["replans"]
        assert len(replans) == 1, replans
        r = replans[0]
        assert r["step"] == 0 and r["action"] == "pick mug" and r["effect"] == "holding mug"
        assert r["evidence"]["tcp_distance_m"] > 0.03 and r["evidence"]["rise_m"] < 0.02
        assert r["hand"] == "empty" and r["init"] == ["(handempty)"] and r["goal"] == ["(holding mug)"]
        assert r["status"] == "SOLVED" and r["skeleton"] == ["pick mug"]
        checks = out.info["effect_checks"]
        assert [c["seen"] for c in checks] == [False, True]
        d = sol.to_dict(out)
        json.dumps(d)
        assert d["replans"] == replans and d["success"] is True
    finally:
        sol.close()


def test_open_loop_runs_the_plan_in_one_call_and_the_missed_grasp_fails(library):
    problem = nodtamp.load_problem(PROBLEMS / "mug_picking.pddl")
    backend = MissedGrasp(make_backend(problem, 2))
    sol = solve(problem, seed=2, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        out = sol.execute(replan=0)
        assert backend.calls == [list(sol.plan.commands)]  # today's open loop: every command in one call
        assert backend.dropped == 1 and not out.success and "replans" not in out.info
        assert sol.to_dict(out)["replans"] == []
    finally:
        sol.close()


@pytest.mark.slow  # two four-skill solves: 60-160 s here
def test_a_mug_knocked_out_of_the_cabinet_is_seen_and_stowed_again(library):
    problem = nodtamp.load_problem(PROBLEMS / "table_clear_hard.pddl")
    backend = KnockedOut(make_backend(problem, 3), "mug_0", nth=2)  # after "insert mug_0 cabinet"
    sol = solve(problem, seed=3, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert sol.skeleton[:2] == ["pick mug_0", "insert mug_0 cabinet"], sol.skeleton
        out = sol.execute(replan=3)
        assert out.success, out.messages  # judged by the simulator's goal check
        (r,) = out.info["replans"]
        assert r["step"] == 1 and r["action"] == "insert mug_0 cabinet" and r["effect"] == "in mug_0 cabinet"
        assert "outside the footprint of cabinet" in r["reason"]
        assert r["hand"] == "empty" and r["init"] == ["(handempty)"]
        assert r["goal"] == ["(in mug_0 cabinet)", "(in mug_1 bin)"]
        assert r["status"] == "SOLVED" and "insert mug_0 cabinet" in r["skeleton"]
        assert [c["seen"] for c in out.info["effect_checks"]][:2] == [True, False]
        assert all(c["seen"] for c in out.info["effect_checks"][2:])
    finally:
        sol.close()


def test_a_frame_slid_in_the_hand_is_registered_there_and_its_insertion_retargeted(library):
    problem = nodtamp.load_problem(PROBLEMS / "tool_hang_stage1.pddl")
    # 4 mm along the pads' width: the peg's clearance in its hole is 5 mm.
    backend = SlidInHand(make_backend(problem, 322), "frame", slide_m=(0.004, 0.0, 0.0))
    sol = solve(problem, seed=322, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        out = sol.execute(replan=2)
        assert out.success, out.messages  # judged by the simulator's goal check
        assert out.info["replans"] == []  # the insertion was moved, not replanned
        pick, insert = out.info["effect_checks"]
        fit = pick["in_hand"]
        assert pick["seen"] and insert["seen"] and fit["believed"] and fit["retargeted"], fit
        assert 0.003 < fit["shift_max_m"] < 0.006, fit
        # The insertion as executed: its set-points moved by the same small correction, the rest as planned.
        planned, executed = sol.plan.steps[1].commands, backend.calls[1]
        assert len(planned) == len(executed)
        for a, b in zip(planned, executed, strict=True):
            if hasattr(a, "T_world_ee"):
                shift = np.linalg.norm(a.T_world_ee[:, :3, 3] - b.T_world_ee[:, :3, 3], axis=1)
                assert 0.002 < shift.max() < 0.008, shift.max()
            else:
                assert b is a
    finally:
        sol.close()


def test_a_mug_for_the_cabinet_is_not_checked_in_the_hand(library):
    """A mug set into a cabinet touches it in a few points: a few millimetres in the hand do not matter,
    and a replan would only risk another plan."""
    problem = nodtamp.load_problem(PROBLEMS / "mug_insertion.pddl")
    backend = SlidInHand(make_backend(problem, 2), "mug", slide_m=(0.0, 0.0, 0.006))
    sol = solve(problem, seed=2, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        out = sol.execute(replan=2)
        assert out.success and out.info["replans"] == [], out.info["replans"]
        assert all("in_hand" not in c for c in out.info["effect_checks"])
    finally:
        sol.close()


def test_a_tool_is_hung_on_the_frame_where_it_is_seen_not_where_the_plan_left_it(library):
    problem = nodtamp.load_problem(PROBLEMS / "tool_hang.pddl")
    T = np.eye(4)
    # 12 mm sideways, after the frame's insertion (the second skill); the plan's hang misses by that much.
    T[:3, 3] = (0.0, 0.012, 0.0)
    backend = MovedTogether(make_backend(problem, 200), ("stand", "frame"), 2, T)
    sol = solve(problem, seed=200, library=library, backend=backend)
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert sol.skeleton == ["pick frame", "insert frame stand", "pick tool", "hang tool frame"], sol.skeleton
        out = sol.execute(replan=2)
        assert out.success, out.messages  # judged by the simulator's goal check
        assert out.info["replans"] == []  # no effect went unseen: the budget is not spent
        hang = out.info["effect_checks"][3]
        fit = hang["placed_target"]
        assert fit["target"] == "frame" and fit["believed"] and fit["retargeted"], fit
        assert 0.009 < fit["shift_median_m"] < 0.015, fit
        assert fit["readapted"] == "SOLVED", fit  # the hang adapted again, to the frame as seen
        # The hang as executed ends about as far from the planned one as the stand was moved.
        planned, executed = sol.plan.steps[3].commands[2], backend.calls[3][2]
        shift = np.linalg.norm(planned.T_world_ee[-1, :3, 3] - executed.T_world_ee[-1, :3, 3])
        assert 0.006 < shift < 0.02, shift
    finally:
        sol.close()
