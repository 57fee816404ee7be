"""Refinement: a bound skeleton made into backend commands -- each chosen demo adapted, joined by motion.

For every step, in order: adapt the chosen demo skill to the observed (and, as the plan moves objects,
moved) clouds; plan a motion to a free pre-pose (:func:`nodtamp.planning.pre_pose.pre_poses`); track the
straight approach, the adapted set-points and the lift or retreat by IK; and update the planning scene
(a picked object rides in the hand, a released one stays where the plan let it go).

The motion planner checks the way to each pre-pose; the approach, the set-points and the retreat are
tracked open loop, so they are checked too, in the same planning scene, by the joints IK tracks them
with (the skill's target and the table left out, :mod:`nodtamp.planning.sweep`). A step that fails says
why as a :class:`RefineFailure`; a :attr:`RefineFailure.SWEEP` (the set-points sweep the arm into another
object) is one another order of the actions may avoid, since that neighbour may be moved first.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand
from nodtamp.geometry import invert_pose
from nodtamp.plan import PlanStep, StageTimer
from nodtamp.planning.grasp_variants import HALF_TURN_Z, first_carried_out, order_by_next_reach
from nodtamp.planning.motion import PlanningScene, to_joint_path
from nodtamp.planning.pre_pose import after_skill, approach_pose, demo_direction, line, pre_poses
from nodtamp.planning.refinement import Refinement, RefineSettings
from nodtamp.planning.step_failure import RefineFailure, StepFailure
from nodtamp.planning.sweep import (
    arm_hits_table,
    follow_ik,
    ik_or_none,
    retreat_clear_of_table,
    same_set_points,
    sweep_collisions,
    sweep_message,
)
from nodtamp.planning.turn_lookahead import Foreseen, tracked_from_pre_pose, turn_for_later
from nodtamp.sim.kinematics import PandaKinematics
from nodtamp.skills import GRIPPER, HAND_OBJECT, AdaptationError, grasp_relation

__all__ = [
    "HALF_TURN_Z", "HELD_GRIPPER_WIDTH_M", "OPEN_GRIPPER_WIDTH_M", "Refinement", "RefineFailure", "RefineSettings",
    "StepFailure", "refine_plan",
]

# Finger opening the planning scene assumes while an object is held (the plan is open loop: the true
# width is only known when executing) and when the hand is empty.
HELD_GRIPPER_WIDTH_M = 0.02
OPEN_GRIPPER_WIDTH_M = 0.08

OUT_OF_REACH_MESSAGE = "the adapted set-points are out of reach"
NO_IK_PRE_POSE_MESSAGE = "no IK for the pre-pose"

Adapt = Callable[[Any, Mapping[str, Any], Mapping[str, str], Mapping], Any]
"""(skill, clouds, bindings, accumulated constraints, [rank=], [next_skill=]) -> ``AdaptedSkill``; raises
``AdaptationError``. ``next_skill``: for a pick, the skill the plan runs next on the object."""


@dataclass(frozen=True, eq=False)
class _Reach:
    """One way into and out of a skill: the motion result to the pre-pose ``pre``, the joints at release
    and at the end of the lift or retreat; or why there is none."""

    res: Any
    pre: np.ndarray | None
    q_release: np.ndarray | None = None
    q_end: np.ndarray | None = None
    reason: RefineFailure | None = None
    message: str = ""
    after: np.ndarray | None = None  # where the lift or retreat ends (4, 4), when it was shortened
    obstacles: tuple[str, ...] = ()  # the objects a sweep hit


class _Refiner:
    """The state of one refinement: the planning scene, the kinematics, the joints, the planner's belief
    of the clouds (the observed ones, moved as the plan moves them), the accumulated constraints."""

    def __init__(
        self, clouds: Mapping[str, Any], q_start: np.ndarray, adapt: Adapt, settings: RefineSettings,
        timer: StageTimer, messages: list[str], seed: int,
    ):
        # A later skill a turn look-ahead adapted is taken as it foresaw it (turn_lookahead.Foreseen).
        self.adapt = Foreseen(adapt)
        self.settings, self.timer, self.messages, self.seed = settings, timer, messages, seed
        self.kin = PandaKinematics()
        self.steps: list[PlanStep] = []
        self.state: Mapping = {}
        t0 = time.perf_counter()
        self.scene = PlanningScene(list(clouds.values()))
        timer.add("motion", time.perf_counter() - t0)
        self.q = q_start.copy()
        # The planner's belief of where each object is: the observed clouds, moved as the plan moves them
        # (a frame put into the stand is where the next skill -- hanging the tool on it -- must look).
        self.clouds = dict(clouds)
        self.motions: dict[str, np.ndarray] = {}  # (4, 4) how the plan moved each cloud since it was seen
        self.T_world_ee_grasp: np.ndarray | None = None
        # (step index, the state it was adapted in, the adapted skill) from a pick's look-ahead.
        self.lookahead: tuple[int, Any, Any] | None = None
        self.candidates: list[Any] = []

    def run(self, skeleton: Any, binding: Any) -> Refinement:
        candidates = self.candidates = list(binding.candidates)
        for i_step, (action, cand) in enumerate(zip(skeleton.actions, candidates, strict=True)):
            next_cand = candidates[i_step + 1] if i_step + 1 < len(candidates) else None
            failure = self._step(i_step, action, cand, next_cand)
            if failure is not None:
                return Refinement(tuple(self.steps), failure)
        return Refinement(tuple(self.steps))

    def picked_later(self, i_step: int) -> set[str]:
        """The objects a step after ``i_step`` of the skeleton picks."""
        return {c.bindings[c.skill.params[0]] for c in self.candidates[i_step + 1:] if c.skill.mode == HAND_OBJECT}

    def _adapted(self, i_step: int, cand: Any, next_cand: Any, rank: int = 0) -> Any:
        """The chosen demo adapted in the current state (the look-ahead's, when it was made in this state);
        a pick knows the skill that follows it (``next_cand``)."""
        if rank == 0 and self.lookahead is not None and self.lookahead[0] == i_step and self.lookahead[1] is self.state:
            return self.lookahead[2]
        kwargs = {"rank": rank} if rank else {}
        if cand.skill.mode == HAND_OBJECT and next_cand is not None:
            kwargs["next_skill"] = next_cand.skill
        return self.adapt(cand.skill, self.clouds, cand.bindings, self.state, **kwargs)

    def _step(self, i_step: int, action: Any, cand: Any, next_cand: Any) -> StepFailure | None:
        """Adapt and connect one step; when the arm cannot carry out the adapted skill, adapt it again from
        the next distinct minima of its key pose (``next_minimum_tries``), the first failure reported."""
        state0 = self.state
        first: StepFailure | None = None
        tried: list[np.ndarray] = []  # the set-points of the attempts that failed
        for rank in range(self.settings.next_minimum_tries + 1):
            self.state = state0
            t0 = time.perf_counter()
            try:
                a = self._adapted(i_step, cand, next_cand, rank)
            except AdaptationError as e:
                self.timer.add("adaptation", time.perf_counter() - t0)
                if rank == 0:
                    self.messages.append(f"adaptation of {action} ({cand.label}) failed: {e}")
                    return StepFailure(RefineFailure.ADAPTATION, str(e), action, cand.label)
                self.messages.append(f"{action}: no further minimum to try ({e})")
                break
            self.timer.add("adaptation", time.perf_counter() - t0)
            if any(same_set_points(a.T_world_ee, T) for T in tried):
                # Another minimum of the key pose that the later steps (a grasp check, a registration) turned
                # into set-points already tried: the arm would fail on them the same way.
                self.messages.append(f"{action}: the minimum of rank {rank} gives set-points already tried")
                continue
            tried.append(np.asarray(a.T_world_ee))
            failure = self._connect_adapted(i_step, action, cand, next_cand, a)
            if failure is None:
                if rank:
                    self.messages.append(f"{action}: carried out from the key pose's minimum of rank {rank}")
                return None
            first = first or failure
            if self.settings.sweep_reorders and set(failure.obstacles) & self.picked_later(i_step):
                return dataclasses.replace(first, cut_short=rank < self.settings.next_minimum_tries)
        return first

    def _connect_adapted(self, i_step: int, action: Any, cand: Any, next_cand: Any, a: Any) -> StepFailure | None:
        """Motion into and out of the adapted skill ``a`` (a pick as adapted or turned half a turn), committed
        to the plan; or why the arm cannot carry it out."""
        self.state = a.constraints
        pick = cand.skill.mode == HAND_OBJECT
        target = a.bindings[cand.skill.target]
        if not pick and self.settings.turn_lookahead:
            a = self._turned_for_later(i_step, action, a)
        poses = a.T_world_ee

        t0 = time.perf_counter()
        direction = None if pick else demo_direction(a)
        # What the retreat may touch: the target, and an object-object skill's released object.
        after_ignore = (target, "table") if pick else (target, "table", a.bindings[cand.skill.params[0]])
        # A parallel-jaw grasp turned half a turn about its approach axis closes on the same contacts;
        # the turned one may be the one the wrist's joint range allows (a pick only: the held object's
        # pose in the hand is what an object-object skill is about).
        half_turned = poses @ HALF_TURN_Z
        variants = [poses, half_turned] if pick else [poses]
        self.lookahead = None

        def ordered() -> list[int]:
            nonlocal t0
            t_look = time.perf_counter()
            in_order, look = order_by_next_reach(
                variants, next_cand, target, self.clouds, self.state, self.adapt, self.kin, self.q, self.seed
            )
            self.lookahead = None if look is None else (i_step + 1, self.state, look)
            self.timer.add("adaptation", dt := time.perf_counter() - t_look)
            t0 += dt  # counted as adaptation, not motion
            return [0, 1] if in_order[0] is variants[0] else [1, 0]

        k, reach = first_carried_out(
            len(variants), lambda k: self._connect(variants[k], pick, target, direction, after_ignore),
            lambda r: r.reason is None, ordered if pick and next_cand is not None else None,
        )
        if reach.reason is None and k == 1:
            poses = half_turned
            self.state = dict(self.state)
            self.state[(target, GRIPPER)] = grasp_relation(poses[-1], np.asarray(self.clouds[target].points))
            self.messages.append(f"{action}: the grasp turned half a turn about its approach axis")
        if reach.reason is not None:
            self.timer.add("motion", time.perf_counter() - t0)
            self.messages.append(f"motion to {action} ({cand.label}) failed: {reach.message}")
            return StepFailure(reach.reason, reach.message, action, cand.label, reach.obstacles)
        self._commit(action, cand, a, poses, pick, target, reach, t0)
        return None

    def _turned_for_later(self, i_step: int, action: Any, a: Any) -> Any:
        """The placement ``a``, turned where that brings a later skill on the placed object into reach
        (:func:`turn_for_later`)."""
        if self.T_world_ee_grasp is None:
            return a
        t0 = time.perf_counter()
        s = self.settings
        hits = functools.partial(arm_hits_table, self.scene) if s.plan_motion else None
        trackable = functools.partial(tracked_from_pre_pose, self.kin, self.q, self.seed, s.approach_m, s.lift_m,
                                      s.retreat_m, arm_hits=hits)
        self.adapt.keep(None)  # the look-ahead adapts on its own belief
        a, message, turn = turn_for_later(a, i_step, self.candidates, self.clouds, self.T_world_ee_grasp,
                                          self.adapt, trackable)
        self.adapt.keep(turn)
        self.timer.add("adaptation", time.perf_counter() - t0)
        if message:
            self.messages.append(f"{action}: {message}")
        return a

    def _commit(
        self, action: Any, cand: Any, a: Any, poses: np.ndarray, pick: bool, target: str, reach: _Reach,
        t0: float,
    ) -> None:
        """Append the step's commands and move the planning scene (and the belief) on with the plan."""
        s = self.settings
        joint_path = to_joint_path(np.asarray(reach.res.path, dtype=float), s.joint_speed_rad_s)
        approach = line(reach.pre, poses[0])
        end = after_skill(poses[-1], pick, s.lift_m, s.retreat_m) if reach.after is None else reach.after
        if reach.after is not None:
            self.messages.append(f"{action}: the retreat stops short of the table")
        retreat = line(poses[-1], end)
        commands = (
            joint_path,
            EESetpoints(approach),
            EESetpoints(poses),
            GripperCommand(pick, 40.0, 0.8),
            EESetpoints(retreat),
        )
        # The planning scene follows the plan: a picked object rides in the hand, a released one stays
        # where the plan let it go.
        if pick:
            self.scene.attach(target, T_ee_obj=invert_pose(poses[-1]))
            self.scene.gripper_width = HELD_GRIPPER_WIDTH_M
            self.T_world_ee_grasp = poses[-1]
        else:
            self.scene.detach(q_release=reach.q_release)
            self.scene.gripper_width = OPEN_GRIPPER_WIDTH_M
            held = a.bindings[cand.skill.params[0]]
            if self.T_world_ee_grasp is not None:
                M = poses[-1] @ invert_pose(self.T_world_ee_grasp)
                self.clouds[held] = self.clouds[held].moved(M)
                self.motions[held] = M @ self.motions.get(held, np.eye(4))
            self.T_world_ee_grasp = None
        self.timer.add("motion", time.perf_counter() - t0)
        info = {"motion_message": reach.res.message, "target": target}
        if not pick:  # the target's cloud as the plan believed it, and how it moved it since it was seen
            info["target_cloud"] = self.clouds[target]
            info["target_motion"] = self.motions.get(target, np.eye(4))
        self.steps.append(PlanStep(str(action), cand.label, a, commands, time.perf_counter() - t0, info))
        self.q = reach.q_end

    def _motion_to(self, pre: np.ndarray, **kwargs: Any) -> Any:
        """A motion result from the current joints to TCP pose ``pre`` (None: no IK for it, straight lines)."""
        s = self.settings
        if s.plan_motion:
            return self.scene.plan_to_pose(self.q, pre, timeout_s=s.motion_timeout_s, seed=self.seed, **kwargs)
        q_pre = ik_or_none(self.kin, pre, self.q, self.seed)
        return None if q_pre is None else self.scene.straight_line(self.q, q_pre, check=False)

    def _connect(
        self, poses: np.ndarray, pick: bool, target: str, direction: np.ndarray | None,
        after_ignore: tuple[str, ...],
    ) -> _Reach:
        """Motion to a free pre-pose, then the straight approach, the set-points and the retreat tracked by
        IK. Pre-poses from the configured distance inwards: one near a wall of another object may not
        leave room for the hand; the skill's own approach takes over from whichever is free."""
        s = self.settings
        res, pre = None, poses[0]
        failed: _Reach | None = None
        after = after_skill(poses[-1], pick, s.lift_m, s.retreat_m)
        for pre in pre_poses(poses, s.approach_m, pick, direction):
            res = self._motion_to(pre)
            if res is None or not res.success:
                continue
            # The arm reaches the pre-pose in one of its IK branches; the set-points may be out of reach
            # from that one (a joint at its limit half-way), and another pre-pose's may not.
            q_release, q_end, hits, end = self._track(res, pre, poses, after, pick, target, after_ignore)
            if q_end is not None and not hits:
                return _Reach(res, pre, q_release, q_end, after=end)
            failed = self._track_failure(res, pre, q_release, hits)
        if failed is not None:
            return failed
        if s.plan_motion and "goal" in getattr(res, "message", ""):
            # Last resort: the held object's (voxel-conservative) model grazes the target.
            pre = approach_pose(poses, s.approach_m, direction=direction)
            res = self._motion_to(pre, ignore=(target,))
        if res is None:
            return _Reach(res, pre, reason=RefineFailure.NO_IK_PRE_POSE, message=NO_IK_PRE_POSE_MESSAGE)
        if not res.success:
            return _Reach(res, pre, reason=RefineFailure.NO_PATH, message=res.message)
        q_release, q_end, hits, end = self._track(res, pre, poses, after, pick, target, after_ignore)
        if q_end is None or hits:
            return self._track_failure(res, pre, q_release, hits)
        return _Reach(res, pre, q_release, q_end, after=end)

    @staticmethod
    def _track_failure(res: Any, pre: np.ndarray, q_release: Any, hits: tuple[Any, ...]) -> _Reach:
        if hits:
            return _Reach(res, pre, q_release, reason=RefineFailure.SWEEP, message=sweep_message(hits),
                          obstacles=tuple(sorted({str(getattr(h, "b", "")) for h in hits} - {""})))
        return _Reach(res, pre, q_release, reason=RefineFailure.OUT_OF_REACH, message=OUT_OF_REACH_MESSAGE)

    def _track(
        self, res: Any, pre: np.ndarray, poses: np.ndarray, after: np.ndarray, pick: bool, target: str,
        after_ignore: tuple[str, ...],
    ) -> tuple[Any, Any, tuple[Any, ...], np.ndarray | None]:
        """q at release and at the end, the approach, set-points and retreat tracked by IK from the motion's
        last configuration (None where it loses them), what the arm (and the held object) sweep into
        on the way other than the skill's target, and where a shortened retreat ends (None: ``after``)."""
        path = np.asarray(res.path, dtype=float)
        into: list = []
        back: list = []
        q_release = follow_ik(self.kin, path[-1], np.concatenate([line(pre, poses[0]), poses]), into)
        q_end = None if q_release is None else follow_ik(self.kin, q_release, line(poses[-1], after), back)
        end, hits = None, ()
        if not pick and q_end is not None and self.settings.plan_motion:
            q_end, back, end, hits = retreat_clear_of_table(self.kin, self.scene, q_release, poses[-1], back,
                                                            self.settings.retreat_m)
        if q_end is not None and not hits and self.settings.plan_motion and self.settings.sweep_check:
            # The motion planner checks only the way to the pre-pose; the adapted set-points are tracked
            # open loop, and a neighbour beside the grasp is in their way (a hand on its way to one mug's
            # handle can hit the mug beside it and push the grasped one by centimetres). The retreat after
            # a release leaves the object behind. The table is left out: a held object's
            # voxel-conservative model reaches a centimetre below it, and a mug set into a bin grazes the
            # table plane by that much.
            hits = sweep_collisions(self.scene, into, (target, "table"))
            if not hits:
                hits = sweep_collisions(self.scene, back, after_ignore, empty_hand=not pick)
        return q_release, q_end, hits, end


def refine_plan(
    skeleton: Any,
    binding: Any,
    clouds: Mapping[str, Any],
    q_start: np.ndarray,
    adapt: Adapt,
    settings: RefineSettings,
    timer: StageTimer,
    messages: list[str],
    seed: int,
    held: str | None = None,
    T_world_ee: np.ndarray | None = None,
) -> Refinement:
    """Adapt every chosen skill of ``binding`` (one candidate per action of ``skeleton``) with ``adapt`` and
    join them with motion from joints ``q_start`` (7,), in a planning scene built from ``clouds`` (name ->
    PointCloud). Seconds go to ``timer`` (``adaptation``, ``motion``), what happened to ``messages``.

    ``held``: an object the hand holds at the start (a replan after a pick); it rides in the hand of the
    planning scene from ``q_start``, with its grasp the TCP pose ``T_world_ee`` (4, 4) in its cloud's frame.
    """
    refiner = _Refiner(clouds, q_start, adapt, settings, timer, messages, seed)
    try:
        if held is not None:  # T_world_ee is then required: the grasp is where the hand is now
            refiner.scene.attach(held, q_grasp=q_start)
            refiner.scene.gripper_width = HELD_GRIPPER_WIDTH_M
            refiner.T_world_ee_grasp = np.asarray(T_world_ee, dtype=float)
            refiner.state = {(held, GRIPPER): grasp_relation(T_world_ee, np.asarray(clouds[held].points))}
        return refiner.run(skeleton, binding)
    finally:
        refiner.scene.close()
