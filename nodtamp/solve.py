"""``solve(problem)``: perceive -> skeleton -> streams/reasoning -> adaptation -> motion, and the ``Solution``.

This module only orchestrates; the algorithms live in ``nodtamp.planning`` (skeletons, streams, the
reasoner, motion), ``nodtamp.skills`` (adaptation, Alg. 1) and ``nodtamp.perception``.

What the planner sees: the backend's ``observe()`` (RGB-D frames, masks, joint state), turned into
segmented point clouds. Ground truth (the scene, meshes, poses) stays inside the backend, which judges
success in ``Solution.execute()``.

A plan is a list of backend steps per skeleton action:

* pick: motion (transit) to a pre-grasp ``approach_m`` back along the skill's own approach direction,
  a straight line onto the adapted trajectory's first pose, the adapted set-points, close, lift
  ``lift_m`` straight up;
* object-object (place / insert / hang): motion (transfer, the held object attached to the hand in the
  planning scene) to the pre-pose, straight line in, the adapted set-points, open, retreat ``retreat_m``
  back along the TCP approach axis (and up for a top-down release).

The motion planner checks the way to each pre-pose; the approach, the set-points and the retreat are
tracked open loop, so they are checked too, in the same planning scene, by the joints IK tracks them
with (the skill's target and the table left out). Where they sweep the arm into another object, the
skeleton is set aside without blocking its actions and the next one is asked for in top-k order
(:meth:`SkeletonGenerator.widen`): that neighbour may be moved first. When every order sweeps into a
neighbour, the first is planned without the check.

Methods (the same pipeline with parts removed or replaced, for the paper's ablations and baselines):
``reasoning`` ``"ucs"`` (ours) or ``"random"`` (o-sr); ``motion`` ``"rrt"`` (ours) or ``"linear"``
(o-mp: joint-space straight lines, unchecked); ``adaptation`` ``"trajectory"`` (ours, the whole skill
trajectory by ndf-optimize), ``"key_pose"`` (ndf+: only the final pose adapted, reached by a straight
approach) or ``"replay"`` (mimicgen+: demo poses replayed in the object frame estimated by registering the
demo cloud to the observed one, no shape adaptation).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.errors import NodTampError, UnknownNameError
from nodtamp.geometry import backed_off, interpolate_poses, invert_pose, lifted

__all__ = ["Method", "METHODS", "Plan", "PlanStep", "Solution", "Status", "solve"]


class Status(enum.Enum):
    SOLVED = "SOLVED"
    NO_SKELETON = "NO_SKELETON"
    NO_BINDING = "NO_BINDING"
    ADAPTATION_FAILED = "ADAPTATION_FAILED"
    MOTION_FAILED = "MOTION_FAILED"
    TIMEOUT = "TIMEOUT"


# Finger opening the planning scene assumes while an object is held (the plan is open loop: the true
# width is only known when executing) and when the hand is empty.
HELD_GRIPPER_WIDTH_M = 0.02
# ndf-optimize budget of solve (random starts, iterations, refinement steps): a third of the
# AdaptSettings defaults' time at the same grasp errors on the held-out mugs (measured, see docs).
# Refinement steps None: the refiner's default (8 Gauss-Newton steps; it was 40 Adam steps).
FAST_ADAPT = (8, 80, None)
HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # a TCP frame turned by pi about its approach (z) axis
OPEN_GRIPPER_WIDTH_M = 0.08

REASONING = ("ucs", "random")
MOTION = ("rrt", "linear")
ADAPTATION = ("trajectory", "key_pose", "replay")


@dataclass(frozen=True)
class Method:
    """A configuration of the pipeline (see the module docstring)."""

    name: str = "ours"
    reasoning: str = "ucs"
    motion: str = "rrt"
    adaptation: str = "trajectory"

    def __post_init__(self) -> None:
        for key, valid in (("reasoning", REASONING), ("motion", MOTION), ("adaptation", ADAPTATION)):
            if getattr(self, key) not in valid:
                raise UnknownNameError(f"method {key}", getattr(self, key), valid)


METHODS: dict[str, Method] = {
    "ours": Method("ours"),
    "o-sr": Method("o-sr", reasoning="random"),
    "o-mp": Method("o-mp", motion="linear"),
    "nsc": Method("nsc", reasoning="random", motion="linear"),
    "ndf+": Method("ndf+", adaptation="key_pose"),
    "mimicgen+": Method("mimicgen+", adaptation="replay"),
}


def get_method(name: str | Method) -> Method:
    if isinstance(name, Method):
        return name
    if name not in METHODS:
        raise UnknownNameError("method", name, METHODS)
    return METHODS[name]


@dataclass(frozen=True, eq=False)
class PlanStep:
    """One skeleton action as planned: the ``action`` string (``pick mug_0``), the chosen demo skill's
    ``label``, the adapted skill, its backend ``commands`` in order, and the motion-planning seconds."""

    action: str
    label: str
    adapted: Any
    commands: tuple[Any, ...]
    motion_s: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Plan:
    """The skeleton, the reasoner's binding (with its cost tables) and the planned steps."""

    skeleton: Any
    binding: Any
    steps: tuple[PlanStep, ...]

    @property
    def commands(self) -> list[Any]:
        return [c for s in self.steps for c in s.commands]


@dataclass(frozen=True, eq=False)
class Solution:
    """The result of :func:`solve` (never None).

    Fields: status; plan (None unless SOLVED, or the partial plan of the last failure); timings
    (seconds per stage: perception, skeleton, reasoning, adaptation, motion, planning_total); messages
    (what happened, in order); method; seed; backend (the world the plan was made in, for ``execute``).
    """

    status: Status
    plan: Plan | None
    timings: Mapping[str, float]
    messages: tuple[str, ...]
    method: Method
    seed: int
    problem: Any = None
    backend: Any = None
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def skeleton(self) -> list[str]:
        """The grounded actions of the (last tried) skeleton, e.g. ``["pick mug_0", "insert mug_0 cabinet"]``."""
        return [str(a) for a in self.plan.skeleton.actions] if self.plan is not None else []

    @property
    def chosen_demos(self) -> list[str]:
        """The demo skill chosen for each skeleton step by the reasoner (same order)."""
        return list(self.plan.binding.labels) if self.plan is not None and self.plan.binding is not None else []

    def execute(self, *, gif: str | Path | None = None, gif_fps: float = 10.0) -> Any:
        """Run the plan in the backend it was made in and judge the goal; returns the backend's ``Outcome``.
        ``gif``: also write an animation of the execution there."""
        if self.status is not Status.SOLVED or self.plan is None:
            raise NodTampError(f"cannot execute a solution with status {self.status.value}: {self.messages[-1:]}")
        if self.backend is None:
            raise NodTampError("this solution has no backend to execute in (it was closed)")
        rec = None
        if gif is not None:
            from nodtamp.sim.video import GifRecorder

            rec = GifRecorder(self.backend, fps=gif_fps)
        try:
            return self.backend.execute(self.plan.commands)
        finally:
            if rec is not None:
                rec.save(gif)

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()

    def to_dict(self, outcome: Any = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "status": self.status.value,
            "method": self.method.name,
            "seed": self.seed,
            "skeleton": self.skeleton,
            "chosen_demos": self.chosen_demos,
            "timings": {k: round(float(v), 4) for k, v in self.timings.items()},
            "messages": list(self.messages),
        }
        if self.plan is not None and self.plan.binding is not None:
            d["binding_cost"] = float(self.plan.binding.cost)
            d["cost_tables"] = [t.to_dict() for t in self.plan.binding.tables]
        if outcome is not None:
            d["success"] = bool(outcome.success)
            d["outcome_messages"] = list(outcome.messages)
        return d


# ------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class SolveSettings:
    """Knobs of :func:`solve` (defaults are the reported configuration).

    n_points: points per perceived cloud; noise_sigma_m: depth noise of the cameras (metres);
    planner / max_skeletons: task planner and how many skeletons to try; approach_m: pre-pose distance
    before each skill segment; lift_m / retreat_m: after a pick / a release; motion_timeout_s: per
    motion query; joint_speed_rad_s: of planned transit/transfer; adapt: ``AdaptSettings``.
    """

    n_points: int = 2000
    noise_sigma_m: float = 0.0
    planner: str = "fast-downward"
    max_skeletons: int = 5
    approach_m: float = 0.08
    lift_m: float = 0.12
    retreat_m: float = 0.10
    motion_timeout_s: float = 10.0
    joint_speed_rad_s: float = 0.8
    adapt: Any = None
    timeout_s: float = 600.0


# ------------------------------------------------------------------------------------------- helpers


# Further pre-pose distances (m) for a held object, tried before ``approach_m``.
FAR_PRE_POSE_M = (0.12, 0.16)


def _line(T0: np.ndarray, T1: np.ndarray, step_m: float = 0.01) -> np.ndarray:
    """(n, 4, 4) TCP set-points from T0 (excluded) to T1, about ``step_m`` apart."""
    n = max(2, int(math.ceil(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / step_m)))
    return interpolate_poses(T0, T1, np.arange(1, n + 1) / n)


def _approach_pose(
    poses: np.ndarray, distance: float, level: bool = False, direction: np.ndarray | None = None
) -> np.ndarray:
    """The first pose moved ``distance`` back along the trajectory's own direction (last -> first, or
    ``direction`` (3,) when given), or along the approach axis when the trajectory barely moves.
    ``level``: a mostly horizontal direction loses its vertical part (a sideways insertion that also
    settles a few mm would otherwise back off upwards, into the slab above the opening)."""
    d = poses[0][:3, 3] - poses[-1][:3, 3] if direction is None else np.asarray(direction, dtype=float)
    if np.linalg.norm(d) < 0.01:
        d = -poses[0][:3, 2]
    if level and abs(d[2]) < 0.5 * np.linalg.norm(d):
        d = np.array([d[0], d[1], 0.0])
    T = poses[0].copy()
    T[:3, 3] += distance * d / np.linalg.norm(d)
    return T


def _follow_ik(kin: Any, q: np.ndarray, poses: np.ndarray, path: list | None = None) -> np.ndarray | None:
    """Joints after tracking ``poses`` from ``q`` the way the controller does (local IK, warm-started);
    each configuration on the way is appended to ``path`` when given."""
    for T in poses:
        res = kin.ik_local(T, q)
        if not res.success:
            res = kin.ik(T, q, n_random=8, max_joint_jump=0.6)
        if not res.success:
            return None
        q = res.q
        if path is not None:
            path.append(np.asarray(q, dtype=float))
    return q


def _sweep_collisions(
    scene: Any, path: list, ignore: tuple[str, ...], empty_hand: bool = False
) -> tuple[Any, ...]:
    """Colliding pairs at the first configuration of ``path`` ((M, 7) joints tracked by IK) that collides
    in the planning scene with objects other than ``ignore``; () when the sweep is free. The held object
    is the scene's, or none with ``empty_hand``."""
    from nodtamp.planning.motion import SCENE_ATTACHMENT

    if len(path) < 1:
        return ()
    hit = scene.first_collision(
        np.asarray(path, dtype=float), ignore=ignore, attached=None if empty_hand else SCENE_ATTACHMENT
    )
    return () if hit is None else hit[1]


# The start of a motion failure's reason when the set-points sweep the arm into another object (a
# neighbour a later skill may move away: the skeleton is set aside, its actions not blocked).
SWEEP_FAILURE = "the adapted set-points sweep the arm into "


def _sweep_message(hits: tuple[Any, ...]) -> str:
    return SWEEP_FAILURE + ", ".join(str(h) for h in hits[:3])


def _moved_cloud(cloud: Any, T: np.ndarray) -> Any:
    """A PointCloud moved rigidly by T (4, 4) (the plan carried its object from grasp to release)."""
    from nodtamp.perception import PointCloud

    pts = np.asarray(cloud.points, dtype=float) @ T[:3, :3].T + T[:3, 3]
    return PointCloud(cloud.name, cloud.category, pts.astype(np.float32))


def _demo_direction(adapted: Any) -> np.ndarray:
    """The skill's direction of motion (last -> first pose, (3,) world) as the demo moved, turned with the
    adapted key pose: a short insertion's adapted poses are each a few mm off, which tilts their own
    first-to-last direction by many degrees, and a pre-pose 8 cm back along it lands a centimetre or two
    beside the opening."""
    demo = np.asarray(adapted.skill.T_world_query, dtype=float)
    R = adapted.T_world_query[-1][:3, :3] @ demo[-1][:3, :3].T
    return R @ (demo[0][:3, 3] - demo[-1][:3, 3])


def _pre_poses(
    poses: np.ndarray, approach_m: float, pick: bool, direction: np.ndarray | None = None
) -> list[np.ndarray]:
    """Pre-poses to try in order: ``approach_m`` back along the trajectory's own direction, then (a pick)
    along the TCP approach axis or (a held object) 2 cm higher -- one that grazes the table or a neighbour
    in the voxel-conservative planning scene may not leave room -- then the same at shorter distances; a
    held object tries the TCP axis only after every distance along the trajectory, and its direction is
    ``direction`` when given (:func:`_demo_direction`).

    A held object (an object-object skill) first also backs off further (:data:`FAR_PRE_POSE_M`): a trimmed
    insertion starts with the object already in the opening, and ``approach_m`` back leaves part of it
    inside (measured: a mug 8 cm back from its cabinet insertion still reached 2 cm past the opening).
    """
    out = []
    distances = [x for x in (approach_m, 0.05, 0.03) if x <= approach_m] or [approach_m]
    if pick:
        for d in distances:
            out.extend((_approach_pose(poses, d), backed_off(poses[0], d)))
        return out
    out.extend(_approach_pose(poses, d, True, direction) for d in FAR_PRE_POSE_M if d > approach_m)
    for d in distances:
        T = _approach_pose(poses, d, direction=direction)
        out.extend((T, lifted(T, 0.02)))
    # The TCP axis last: a held object's insertion direction is the trajectory's, and the hand may hold it
    # crosswise (a frame picked top-down and stood up in its stand has a horizontal TCP axis, and backing
    # off along it puts the peg beside the post, then drives it sideways into it).
    out.extend(backed_off(poses[0], d) for d in distances)
    return out


def _order_by_next_reach(
    variants: list[np.ndarray], next_cand: Any, target: str, clouds: Mapping[str, Any], state: Mapping,
    method: Any, adapt_settings: Any, model_provider: Any, kin: Any, q: np.ndarray, seed: int,
) -> tuple[list[np.ndarray], Any]:
    """The grasp variants of a pick (as is, turned half a turn) with those first whose next skill -- an
    object-object skill on the picked object -- the arm can track: its key pose in reach, and its
    set-points followed from the first one's IK.

    A bar or a rim grasped from above closes on the same contacts either way round, but the next skill
    carries the object in the hand: with the grasp turned, its TCP poses turn by the same half turn about
    their approach axis (``T_obj_ee`` is post-multiplied by it), which may leave the wrist's range (a
    tool hung on a hook from the far side). Looked ahead by adapting the next skill once (its object
    poses do not depend on the grasp); the order is kept when every variant or none reaches. Returns the
    ordered variants and that adaptation (None when there was none): with ``state`` holding the first
    variant's grasp it is the next step's own, which then need not adapt again."""
    from nodtamp.skills import GRIPPER, HAND_OBJECT, AdaptationError, grasp_relation
    from nodtamp.skills.baselines import adapt_with

    skill = next_cand.skill
    if skill.mode == HAND_OBJECT or next_cand.bindings.get(skill.params[0], skill.params[0]) != target:
        return variants, None
    look = dict(state)
    look[(target, GRIPPER)] = grasp_relation(variants[0][-1], np.asarray(clouds[target].points))
    try:
        a = adapt_with(
            method.adaptation, skill, clouds, next_cand.bindings, look,
            model_provider=model_provider, settings=adapt_settings,
        )
    except AdaptationError:
        return variants, None
    def reaches(poses: np.ndarray) -> bool:
        # The key pose, then the skill's set-points tracked up to it from their first pose's IK: a key pose
        # in reach may still leave the way in beyond the joint limits (a frame carried into its stand).
        if _ik_or_none(kin, poses[-1], q, seed) is None:
            return False
        q_first = _ik_or_none(kin, poses[0], q, seed)
        return q_first is not None and _follow_ik(kin, q_first, poses) is not None

    reach = [reaches(a.T_world_ee @ (HALF_TURN_Z if k else np.eye(4))) for k in range(2)]
    if reach[0] or not reach[1]:
        return variants, a
    return [variants[1], variants[0]], a


def _ik_or_none(kin: Any, T: np.ndarray, q: np.ndarray, seed: int) -> np.ndarray | None:
    res = kin.ik(T, q, n_random=20, rng=np.random.default_rng(seed))
    return res.q if res.success else None


def _after_skill(T_last: np.ndarray, pick: bool, settings: SolveSettings) -> np.ndarray:
    """Where the TCP goes after a skill: ``lift_m`` straight up after a pick, ``retreat_m`` back after a
    release."""
    return lifted(T_last, settings.lift_m) if pick else _retreat(T_last, settings.retreat_m)


def _retreat(T_release: np.ndarray, distance: float) -> np.ndarray:
    """Back off along the approach axis; a top-down release (approach pointing down) also goes up."""
    T = backed_off(T_release, distance)
    if T_release[2, 2] < -0.7:
        T = lifted(T_release, distance)
    return T


def _step_skills(domain: Any, library: Any, action: Any, use_symbols: bool) -> list[Any]:
    """The library skills that can carry out a grounded action: the operator's demos whose grasp constraint
    lies in the action's grasp symbol (with ``use_symbols``), else every demo of the operator."""
    op = domain.operator(action.operator)
    labels = op.labels
    if use_symbols and action.symbols:
        labels = domain.candidates(action.operator, action.symbols[-1])
    by_label = {s.label: s for s in library}
    return [by_label[lb] for lb in labels if lb in by_label]


class _Timer:
    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, key: str, seconds: float) -> None:
        self.t[key] = self.t.get(key, 0.0) + seconds


# ------------------------------------------------------------------------------------------- solve


def solve(
    problem: Any,
    *,
    seed: int = 0,
    method: str | Method = "ours",
    settings: SolveSettings | None = None,
    library: Any = None,
    backend: Any = None,
    model_provider: Any = None,
) -> Solution:
    """Plan ``problem`` (a ``nodtamp.planning.Problem`` or a path to its PDDL file) in its scene drawn
    with ``seed``.

    Args:
        method: a name in ``METHODS`` or a ``Method``.
        settings: ``SolveSettings``.
        library: a ``SkillLibrary`` (default: built from the problem's domain).
        backend: an existing backend to observe and later execute in (default: the problem's simulated
            scene for ``seed``).
        model_provider: category -> NDF model (default: the shipped weights).

    Returns a :class:`Solution`; planning failures are statuses, not exceptions.
    """
    from nodtamp.perception import segment_point_clouds
    from nodtamp.planning.problem import load_problem
    from nodtamp.skills import AdaptSettings, SkillLibrary

    t_start = time.perf_counter()
    method = get_method(method)
    settings = settings or SolveSettings()
    adapt_settings = settings.adapt or AdaptSettings(
        n_starts=FAST_ADAPT[0], iters=FAST_ADAPT[1], refine_iters=FAST_ADAPT[2], seed=seed
    )
    if isinstance(problem, (str, Path)):
        problem = load_problem(problem)
    timer = _Timer()
    messages: list[str] = []
    if library is None:
        library = SkillLibrary.from_domain(problem.domain_dir, model_provider=model_provider)
    if backend is None:
        backend = problem.make_backend(seed)

    def finish(status: Status, plan: Plan | None = None, **info: Any) -> Solution:
        timer.t["planning_total"] = time.perf_counter() - t_start
        for k in ("perception", "skeleton", "reasoning", "adaptation", "motion"):
            timer.t.setdefault(k, 0.0)
        return Solution(status, plan, dict(timer.t), tuple(messages), method, int(seed), problem, backend, info)

    # Perception.
    t0 = time.perf_counter()
    obs = backend.observe()
    clouds = segment_point_clouds(
        obs, settings.n_points, noise_sigma_m=settings.noise_sigma_m, rng=np.random.default_rng(seed)
    )
    q_start = np.asarray(obs.joint_positions, dtype=float)
    timer.add("perception", time.perf_counter() - t0)

    # Skeletons, bound lazily; what cannot be bound is blocked and the next skeleton is asked for.
    from nodtamp.planning.reasoner import random_binding, solve_binding
    from nodtamp.planning.skeleton import NoSkeletonError, SkeletonGenerator
    from nodtamp.planning.streams import StepStream

    t0 = time.perf_counter()
    try:
        gen = SkeletonGenerator(problem.domain, problem, planner=settings.planner)
    except NoSkeletonError as e:
        timer.add("skeleton", time.perf_counter() - t0)
        messages.append(str(e))
        return finish(Status.NO_SKELETON)
    timer.add("skeleton", time.perf_counter() - t0)
    rng = np.random.default_rng(seed)
    last_status, last_plan = Status.NO_SKELETON, None
    swept: list[tuple[Any, Any]] = []  # skeletons set aside because their set-points swept into a neighbour
    tried = 0
    while tried < settings.max_skeletons:
        if time.perf_counter() - t_start > settings.timeout_s:
            messages.append(f"timeout after {settings.timeout_s:.0f} s")
            return finish(Status.TIMEOUT, last_plan)
        t0 = time.perf_counter()
        try:
            skeleton = gen.next()
        except NoSkeletonError as e:
            timer.add("skeleton", time.perf_counter() - t0)
            messages.append(str(e))
            break
        timer.add("skeleton", time.perf_counter() - t0)
        tried += 1
        messages.append(f"skeleton {tried}: " + ", ".join(str(a) for a in skeleton.actions))

        t0 = time.perf_counter()
        streams, blocked = [], None
        for action in skeleton.actions:
            skills = _step_skills(problem.domain, library, action, use_symbols=method.reasoning == "ucs")
            if not skills:
                blocked = action
                break
            streams.append(StepStream(skills, action.objects))
        binding = None
        if blocked is None:
            goal_refs = _goal_references(problem, library)
            binding = (
                solve_binding(streams, goal_refs) if method.reasoning == "ucs" else random_binding(streams, rng)
            )
        timer.add("reasoning", time.perf_counter() - t0)
        if binding is None:
            act = blocked or skeleton.actions[0]
            messages.append(f"no demo binds {act}; blocked")
            gen.block(act)
            last_status = Status.NO_BINDING
            continue
        messages.append(
            "binding: "
            + ", ".join(f"{a} <- {c.label}" for a, c in zip(skeleton.actions, binding.candidates, strict=True))
            + f" (cost {binding.cost:.3f})"
        )

        plan, status, failed_action = _plan_motions(
            skeleton, binding, clouds, q_start, backend, method, settings, adapt_settings, model_provider,
            timer, messages, seed,
        )
        if status is Status.SOLVED:
            return finish(Status.SOLVED, plan)
        last_status, last_plan = status, plan
        if failed_action is not None:
            gen.block(failed_action)
        elif status is Status.MOTION_FAILED:
            gen.widen()  # another order of the same actions (the set-points' sweep hit a neighbour)
            swept.append((skeleton, binding))
    if swept and time.perf_counter() - t_start <= settings.timeout_s:
        # No order keeps the set-points clear of the neighbours in the (voxel-conservative) planning scene,
        # which reaches up to a voxel beyond the surfaces: the first such skeleton is planned without the
        # sweep check, as the plan would be without it (TableClearHard seed 6: both orders graze the other
        # mug by 0.3-1.6 mm in the scene, and the executed plan succeeds).
        skeleton, binding = swept[0]
        messages.append("every order sweeps the arm into a neighbour; planning the first without the sweep check")
        plan, status, _ = _plan_motions(
            skeleton, binding, clouds, q_start, backend, method, settings, adapt_settings, model_provider,
            timer, messages, seed, sweep_check=False,
        )
        if status is Status.SOLVED:
            return finish(Status.SOLVED, plan)
        last_status, last_plan = status, plan
    if last_status is Status.NO_SKELETON and not any("skeleton" in m for m in messages):
        messages.append("no skeleton")
    return finish(last_status, last_plan)


def _goal_references(problem: Any, library: Any) -> dict[tuple[str, str], list[Any]]:
    """Goal relation (obj, target) -> the library's effect constraints of demos that produced a relation
    between objects of the same categories (the reasoner's goal term)."""
    refs: dict[tuple[str, str], list[Any]] = {}
    cats = problem.objects
    for atom in problem.scene_goal:
        if len(atom) != 3:
            continue
        _, a, b = atom
        for s in library:
            for c in s.eff:
                if len(s.params) == 2 and (s.categories[s.params[0]], s.categories[s.params[1]]) == (
                    cats.get(a),
                    cats.get(b),
                ):
                    refs.setdefault((a, b), []).append(c)
    return refs


def _plan_motions(
    skeleton: Any,
    binding: Any,
    clouds: Mapping[str, Any],
    q_start: np.ndarray,
    backend: Any,
    method: Method,
    settings: SolveSettings,
    adapt_settings: Any,
    model_provider: Any,
    timer: _Timer,
    messages: list[str],
    seed: int,
    sweep_check: bool = True,
) -> tuple[Plan | None, Status, Any]:
    """Adapt every chosen skill and join them with motion; returns (plan, status, action to block).
    ``sweep_check``: a skill whose tracked set-points sweep the arm into another object fails (motion
    planning methods only)."""
    from nodtamp.backend import EESetpoints, GripperCommand
    from nodtamp.planning.motion import PlanningScene, to_joint_path
    from nodtamp.sim.kinematics import PandaKinematics
    from nodtamp.skills import GRIPPER, HAND_OBJECT, AdaptationError, grasp_relation
    from nodtamp.skills.baselines import adapt_with

    kin = PandaKinematics()
    steps: list[PlanStep] = []
    state: dict = {}
    t0 = time.perf_counter()
    scene = PlanningScene(list(clouds.values()))
    timer.add("motion", time.perf_counter() - t0)
    q = q_start.copy()
    # The planner's belief of where each object is: the observed clouds, moved as the plan moves them
    # (a frame put into the stand is where the next skill -- hanging the tool on it -- must look).
    clouds = dict(clouds)
    T_world_ee_grasp: np.ndarray | None = None
    try:
        candidates = list(binding.candidates)
        # (step index, the state it was adapted in, the adapted skill) from a pick's look-ahead.
        lookahead: tuple[int, Any, Any] | None = None
        for i_step, (action, cand) in enumerate(zip(skeleton.actions, candidates, strict=True)):
            t0 = time.perf_counter()
            try:
                if lookahead is not None and lookahead[0] == i_step and lookahead[1] is state:
                    a = lookahead[2]
                else:
                    a = adapt_with(
                        method.adaptation, cand.skill, clouds, cand.bindings, state,
                        model_provider=model_provider, settings=adapt_settings,
                    )
            except AdaptationError as e:
                timer.add("adaptation", time.perf_counter() - t0)
                messages.append(f"adaptation of {action} ({cand.label}) failed: {e}")
                return Plan(skeleton, binding, tuple(steps)), Status.ADAPTATION_FAILED, action
            timer.add("adaptation", time.perf_counter() - t0)
            state = a.constraints
            poses = a.T_world_ee
            pick = cand.skill.mode == HAND_OBJECT
            target = a.bindings[cand.skill.target]

            t0 = time.perf_counter()

            direction = None if pick else _demo_direction(a)
            # What the retreat may touch: the target, and an object-object skill's released object.
            after_ignore = (target, "table") if pick else (target, "table", a.bindings[cand.skill.params[0]])

            def connect(
                poses: np.ndarray, q: np.ndarray = q, pick: bool = pick, target: str = target,
                direction: np.ndarray | None = direction, after_ignore: tuple[str, ...] = after_ignore,
            ) -> tuple[Any, np.ndarray, Any, Any, str]:
                """Motion to a free pre-pose, then the straight approach, the set-points and the retreat
                tracked by IK: (motion result, pre-pose, q at release, q at the end, why it failed)."""
                # Pre-poses from the configured distance inwards: one near a wall of another object may
                # not leave room for the hand; the skill's own approach takes over from whichever is free.
                res, pre = None, poses[0]
                why = ""
                after = _after_skill(poses[-1], pick, settings)

                def track(res: Any, pre: np.ndarray) -> tuple[Any, Any, tuple[Any, ...]]:
                    """q at release and at the end, the approach, set-points and retreat tracked by IK from
                    the motion's last configuration (None where it loses them), and what the arm (and the
                    held object) sweep into on the way other than the skill's target."""
                    path = np.asarray(res.path, dtype=float)
                    into: list = []
                    back: list = []
                    q_release = _follow_ik(kin, path[-1], np.concatenate([_line(pre, poses[0]), poses]), into)
                    q_end = None if q_release is None else _follow_ik(kin, q_release, _line(poses[-1], after), back)
                    hits: tuple[Any, ...] = ()
                    if q_end is not None and method.motion == "rrt" and sweep_check:
                        # The motion planner checks only the way to the pre-pose; the adapted set-points
                        # are tracked open loop, and a neighbour beside the grasp is in their way
                        # (TableClearHard seeds 0 and 2: the hand hit mug_1 on its way to mug_0's handle and
                        # pushed mug_0 1-6 cm). The retreat after a release leaves the object behind.
                        # The table is left out: a held object's voxel-conservative model reaches a
                        # centimetre below it, and a mug set into a bin grazes the table plane by that much.
                        hits = _sweep_collisions(scene, into, (target, "table"))
                        if not hits:
                            hits = _sweep_collisions(scene, back, after_ignore, empty_hand=not pick)
                    return q_release, q_end, hits

                for pre in _pre_poses(poses, settings.approach_m, pick, direction):
                    if method.motion == "rrt":
                        res = scene.plan_to_pose(q, pre, timeout_s=settings.motion_timeout_s, seed=seed)
                    else:
                        q_pre = _ik_or_none(kin, pre, q, seed)
                        res = None if q_pre is None else scene.straight_line(q, q_pre, check=False)
                    if res is None or not res.success:
                        continue
                    # The arm reaches the pre-pose in one of its IK branches; the set-points may be out of
                    # reach from that one (a joint at its limit half-way), and another pre-pose's may not.
                    q_release, q_end, hits = track(res, pre)
                    if q_end is not None and not hits:
                        return res, pre, q_release, q_end, ""
                    why = _sweep_message(hits) if hits else "the adapted set-points are out of reach"
                if why:
                    return res, pre, None, None, why
                failed = res is None or not res.success
                if method.motion == "rrt" and failed and "goal" in getattr(res, "message", ""):
                    # Last resort: the held object's (voxel-conservative) model grazes the target.
                    pre = _approach_pose(poses, settings.approach_m, direction=direction)
                    res = scene.plan_to_pose(
                        q, pre, ignore=(target,), timeout_s=settings.motion_timeout_s, seed=seed
                    )
                if res is None or not res.success:
                    return res, pre, None, None, "no IK for the pre-pose" if res is None else res.message
                q_release, q_end, hits = track(res, pre)
                if q_end is None:
                    return res, pre, q_release, None, "the adapted set-points are out of reach"
                if hits:
                    return res, pre, q_release, None, _sweep_message(hits)
                return res, pre, q_release, q_end, ""

            # A parallel-jaw grasp turned half a turn about its approach axis closes on the same contacts;
            # the turned one may be the one the wrist's joint range allows (a pick only: the held object's
            # pose in the hand is what an object-object skill is about).
            turned = poses @ HALF_TURN_Z
            variants = [poses, turned] if pick else [poses]
            lookahead = None
            if pick and i_step + 1 < len(candidates):
                t_look = time.perf_counter()
                variants, look = _order_by_next_reach(
                    variants, candidates[i_step + 1], target, clouds, state, method, adapt_settings,
                    model_provider, kin, q, seed,
                )
                lookahead = None if look is None else (i_step + 1, state, look)
                dt = time.perf_counter() - t_look
                timer.add("adaptation", dt)
                t0 += dt  # counted as adaptation, not motion
            for variant in variants:
                res, pre, q_release, q_end, why = connect(variant)
                if not why:
                    if variant is turned:
                        poses = variant
                        state = dict(state)
                        state[(target, GRIPPER)] = grasp_relation(poses[-1], np.asarray(clouds[target].points))
                        messages.append(f"{action}: the grasp turned half a turn about its approach axis")
                    break
            if why:
                timer.add("motion", time.perf_counter() - t0)
                messages.append(f"motion to {action} ({cand.label}) failed: {why}")
                # A neighbour in the way of the set-points may be gone in another order of the actions: the
                # next skeleton is tried without forbidding this action everywhere.
                movable = why.startswith(SWEEP_FAILURE)
                return Plan(skeleton, binding, tuple(steps)), Status.MOTION_FAILED, None if movable else action
            path = np.asarray(res.path, dtype=float)
            joint_path = to_joint_path(path, settings.joint_speed_rad_s)
            approach = _line(pre, poses[0])
            after = _after_skill(poses[-1], pick, settings)
            retreat = _line(poses[-1], after)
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
                scene.attach(target, T_ee_obj=invert_pose(poses[-1]))
                scene.gripper_width = HELD_GRIPPER_WIDTH_M
                T_world_ee_grasp = poses[-1]
            else:
                scene.detach(q_release=q_release)
                scene.gripper_width = OPEN_GRIPPER_WIDTH_M
                held = a.bindings[cand.skill.params[0]]
                if T_world_ee_grasp is not None:
                    clouds[held] = _moved_cloud(clouds[held], poses[-1] @ invert_pose(T_world_ee_grasp))
                T_world_ee_grasp = None
            timer.add("motion", time.perf_counter() - t0)
            steps.append(
                PlanStep(
                    str(action), cand.label, a, commands, time.perf_counter() - t0,
                    {"motion_message": res.message, "target": target},
                )
            )
            q = q_end
    finally:
        scene.close()
    return Plan(skeleton, binding, tuple(steps)), Status.SOLVED, None
