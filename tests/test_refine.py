"""Refinement: failures as typed reasons (real Panda kinematics and planning scene, fake adapted skills)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from nodtamp.geometry import make_pose
from nodtamp.perception import PointCloud
from nodtamp.plan import StageTimer
from nodtamp.planning.refine import (
    OUT_OF_REACH_MESSAGE,
    RefineFailure,
    RefineSettings,
    StepFailure,
    refine_plan,
)
from nodtamp.sim import HOME_JOINTS
from nodtamp.skills import HAND_OBJECT, AdaptationError
from nodtamp.solve import SolveSettings

SKILL = SimpleNamespace(mode=HAND_OBJECT, target="obj", params=("obj",))
CAND = SimpleNamespace(skill=SKILL, bindings={"obj": "box"}, label="box_pick")
SKELETON = SimpleNamespace(actions=("pick box",))
BINDING = SimpleNamespace(candidates=(CAND,))
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


def _clouds():
    rng = np.random.default_rng(0)
    box = np.float32([0.5, 0.0, 0.03]) + rng.uniform(-0.03, 0.03, (800, 3)).astype(np.float32)
    return {"box": PointCloud("box", "bin", box)}


def _adapt_to(poses):
    def adapt(skill, clouds, bindings, constraints, **_):
        return SimpleNamespace(skill=skill, bindings=dict(bindings), T_world_ee=poses, constraints={})

    return adapt


def _refine(adapt, **settings):
    timer, messages = StageTimer(), []
    out = refine_plan(SKELETON, BINDING, _clouds(), HOME_JOINTS, adapt, RefineSettings(**settings), timer, messages, 0)
    return out, messages, timer


def test_settings_defaults_are_solves():
    s, r = SolveSettings(), RefineSettings()
    for k in ("approach_m", "lift_m", "retreat_m", "motion_timeout_s", "joint_speed_rad_s"):
        assert getattr(s, k) == getattr(r, k)
    assert r.plan_motion and r.sweep_check


def test_only_a_sweep_may_go_away_in_another_order():
    for reason in RefineFailure:
        assert StepFailure(reason, "m", "pick box", "box_pick").movable is (reason is RefineFailure.SWEEP)


def test_an_adaptation_error_is_an_adaptation_failure():
    def adapt(*_, **__):
        raise AdaptationError("no held object")

    out, messages, timer = _refine(adapt)
    assert out.steps == () and out.failure.reason is RefineFailure.ADAPTATION
    assert out.failure.action == "pick box" and out.failure.label == "box_pick"
    assert messages == ["adaptation of pick box (box_pick) failed: no held object"]
    assert set(timer.t) == {"adaptation", "motion"}  # the planning scene's build counts as motion


def test_an_out_of_reach_skill_has_no_ik_for_its_pre_pose_with_straight_lines():
    far = np.stack([make_pose(TOP_DOWN, [2.5, 0.0, 0.3 - 0.01 * i]) for i in range(5)])
    out, messages, _ = _refine(_adapt_to(far), plan_motion=False)
    assert out.steps == () and out.failure.reason is RefineFailure.NO_IK_PRE_POSE
    assert messages[-1] == "motion to pick box (box_pick) failed: no IK for the pre-pose"
    assert not out.failure.movable


@pytest.mark.parametrize("plan_motion", [True, False])
def test_set_points_ik_loses_are_out_of_reach(plan_motion):
    # The pre-pose is in reach, the set-points run on 2 m beyond it: IK loses them on the way.
    T_pre = make_pose(TOP_DOWN, [0.5, 0.0, 0.35])
    poses = np.stack([make_pose(TOP_DOWN, [0.5 + 0.1 * i, 0.0, 0.25]) for i in range(20)])
    poses[0] = make_pose(TOP_DOWN, [0.5, 0.0, 0.27])
    assert np.linalg.norm(T_pre[:3, 3] - poses[0][:3, 3]) < 0.1
    out, messages, _ = _refine(_adapt_to(poses), plan_motion=plan_motion, motion_timeout_s=2.0)
    assert out.failure is not None and out.failure.reason is RefineFailure.OUT_OF_REACH
    assert out.failure.message == OUT_OF_REACH_MESSAGE
    assert messages[-1] == f"motion to pick box (box_pick) failed: {OUT_OF_REACH_MESSAGE}"


def _adapt_by_rank(poses_of_rank):
    """An adapt whose answer depends on the rank asked for; records the ranks asked."""
    asked = []

    def adapt(skill, clouds, bindings, constraints, rank=0, **_):
        asked.append(rank)
        if rank >= len(poses_of_rank):
            raise AdaptationError(f"no minimum of rank {rank}")
        return SimpleNamespace(skill=skill, bindings=dict(bindings), T_world_ee=poses_of_rank[rank], constraints={})

    return adapt, asked


def _top_down_pick(x):
    return np.stack([make_pose(TOP_DOWN, [x, 0.0, 0.12 - 0.01 * i]) for i in range(5)])


def test_a_step_out_of_reach_is_adapted_again_from_the_next_minimum():
    adapt, asked = _adapt_by_rank([_top_down_pick(2.5), _top_down_pick(2.6), _top_down_pick(0.5)])
    out, messages, _ = _refine(adapt, plan_motion=False, next_minimum_tries=3)
    assert out.failure is None and len(out.steps) == 1
    assert asked == [0, 1, 2]
    assert np.allclose(out.steps[0].adapted.T_world_ee[:, 0, 3], 0.5)
    assert messages[-1] == "pick box: carried out from the key pose's minimum of rank 2"


def test_without_next_minimum_tries_the_best_minimum_alone_is_tried():
    adapt, asked = _adapt_by_rank([_top_down_pick(2.5), _top_down_pick(0.5)])
    out, _, _ = _refine(adapt, plan_motion=False)
    assert asked == [0] and out.failure.reason is RefineFailure.NO_IK_PRE_POSE


def test_when_the_minima_run_out_the_first_failure_is_reported():
    adapt, asked = _adapt_by_rank([_top_down_pick(2.5), _top_down_pick(2.6)])
    out, messages, _ = _refine(adapt, plan_motion=False, next_minimum_tries=3)
    assert asked == [0, 1, 2]
    assert out.failure.reason is RefineFailure.NO_IK_PRE_POSE and out.steps == ()
    assert messages[-1] == "pick box: no further minimum to try (no minimum of rank 2)"

