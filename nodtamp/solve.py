"""``solve(problem)``: perceive -> skeleton -> bind -> adapt -> refine -> motion, returning a ``Solution``.

This module only orchestrates; the algorithms live in ``nodtamp.planning`` (skeletons, streams, the
reasoner, refinement and motion), ``nodtamp.skills`` (adaptation, Alg. 1) and ``nodtamp.perception``. The
methods it runs are in :mod:`nodtamp.methods`, its records (``Status``, ``Plan``, ``Solution``) in
:mod:`nodtamp.plan`.

What the planner sees: the backend's ``observe()`` (RGB-D frames, masks, joint state), turned into
segmented point clouds. Ground truth (the scene, meshes, poses) stays inside the backend, which judges
success in ``Solution.execute()``. The backend is handed in (``backend``, or ``backend_factory(problem,
seed)``); ``nodtamp.solve`` supplies the simulated scene of a problem.

Skeletons are bound lazily: a skeleton no demo binds is blocked and the next one is asked for. A bound
skeleton is refined step by step (:func:`nodtamp.planning.refine.refine_plan`); a step that fails blocks
its action, except where the set-points sweep the arm into another object: then the skeleton is set
aside without blocking its actions and the next one is asked for in top-k order
(:meth:`SkeletonGenerator.widen`), since that neighbour may be moved first. When every order sweeps into a
neighbour, the first is planned without the check.

A problem whose init holds an object (``(holding mug_0 g_mug_1)``: a replan from an observed state,
:mod:`nodtamp.planning.replanning`) is refined from that grasp: the object observed in the hand rides in
it from the start. Every ``Solution`` carries its ``closed_loop`` (the same method, settings, library
and backend replan there), which ``Solution.execute(replan=N)`` runs.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.errors import NodTampError
from nodtamp.methods import Method, Motion, Reasoning, get_method
from nodtamp.plan import STAGES, Plan, Solution, StageTimer, Status

__all__ = ["FAST_ADAPT", "AdaptBudget", "SolveSettings", "solve"]


@dataclass(frozen=True)
class AdaptBudget:
    """An ndf-optimize budget: random starts, iterations of the random-start solves, trajectory
    refinement steps (None: the refiner's default); ``n_starts_se3`` / ``iters_se3``: the starts and
    iterations of a full SE(3) pose search (the upright prior off; None: ``n_starts`` / ``iters``)."""

    n_starts: int
    iters: int
    refine_iters: int | None = None
    n_starts_se3: int | None = None
    iters_se3: int | None = None


# ndf-optimize budget of solve: a third of the AdaptSettings defaults' time at the same grasp errors on the
# held-out mugs (measured, see docs). Refinement steps None: the refiner's default (8 Gauss-Newton steps; it
# was 40 Adam steps).
# The full SE(3) search (the paper's, every correction off) draws its starts' rotations from all of SO(3),
# not from headings alone: with 8 of them the perceived rim picks of the held-out mugs missed the true grasp's
# basin on 2 of 9 (a found grasp scoring worse than the true one), with 12 or 16 on none. Its starts also lie
# farther from their basins, and 80 iterations left placements short of them: a peg's query frame over its
# stand found at 2-4 times the true pose's descriptor distance, tilted 22-111 deg, where 300 iterations (the
# AdaptSettings default) reach below the true pose's distance (measured on ToolHang development scenes;
# MugInsertion there: 10 of 20 -> 13 with 150 iterations, 15 with 300).
FAST_ADAPT = AdaptBudget(n_starts=8, iters=80, refine_iters=None, n_starts_se3=16, iters_se3=300)


@dataclass(frozen=True)
class SolveSettings:
    """Knobs of :func:`solve` (defaults are the reported configuration).

    n_points: points per perceived cloud; noise_sigma_m: depth noise of the cameras (metres);
    planner / max_skeletons: task planner and how many skeletons to try; approach_m: pre-pose distance
    before each skill segment; lift_m / retreat_m: after a pick / a release; motion_timeout_s: per
    motion query; joint_speed_rad_s: of planned transit/transfer; adapt: ``AdaptSettings`` (default:
    :data:`FAST_ADAPT` with the solve's seed).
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


BackendFactory = Callable[[Any, int], Any]
"""(problem, seed) -> a backend with the problem's scene (``nodtamp.tasks.make_backend``)."""


def _adapt_settings(method: Method, settings: SolveSettings, seed: int) -> Any:
    """``settings.adapt`` or :data:`FAST_ADAPT`; every correction outside the paper off for a method
    without corrections."""
    from nodtamp.skills import AdaptSettings, Corrections

    adapt = settings.adapt or AdaptSettings(
        n_starts=FAST_ADAPT.n_starts, iters=FAST_ADAPT.iters, refine_iters=FAST_ADAPT.refine_iters, seed=seed
    )
    if method.corrections:
        return adapt
    on = {c: True for c in method.with_corrections}
    adapt = dataclasses.replace(adapt, corrections=dataclasses.replace(Corrections.off(), **on))
    if settings.adapt is None and not adapt.corrections.upright_prior:
        adapt = dataclasses.replace(adapt, n_starts=FAST_ADAPT.n_starts_se3 or FAST_ADAPT.n_starts,
                                    iters=FAST_ADAPT.iters_se3 or FAST_ADAPT.iters)
    return adapt


def _refine_settings(method: Method, settings: SolveSettings, adapt_settings: Any) -> Any:
    from nodtamp.planning.refine import RefineSettings

    c = adapt_settings.corrections

    return RefineSettings(
        approach_m=settings.approach_m,
        lift_m=settings.lift_m,
        retreat_m=settings.retreat_m,
        motion_timeout_s=settings.motion_timeout_s,
        joint_speed_rad_s=settings.joint_speed_rad_s,
        plan_motion=method.motion is Motion.RRT,
        next_minimum_tries=int(c.next_minimum_tries) if c.next_minimum else 0,
        turn_lookahead=bool(c.turn_lookahead),
        sweep_reorders=bool(c.next_minimum and c.next_minimum_tries),
    )


def _status(refinement: Any) -> Status:
    from nodtamp.planning.refine import RefineFailure

    if refinement.failure is None:
        return Status.SOLVED
    return Status.ADAPTATION_FAILED if refinement.failure.reason is RefineFailure.ADAPTATION else Status.MOTION_FAILED


def _bind(skeleton: Any, problem: Any, library: Any, method: Method, rng: np.random.Generator) -> tuple[Any, Any]:
    """(the reasoner's binding of ``skeleton`` or None, the action no demo carries out or None)."""
    from nodtamp.planning.reasoner import goal_references, random_binding, solve_binding
    from nodtamp.planning.streams import StepStream, step_skills

    streams = []
    ucs = method.reasoning is Reasoning.UCS
    for action in skeleton.actions:
        skills = step_skills(problem.domain, library, action, use_symbols=ucs)
        if not skills:
            return None, action
        streams.append(StepStream(skills, action.objects))
    goal_refs = goal_references(problem, library)
    return (solve_binding(streams, goal_refs) if ucs else random_binding(streams, rng)), None


# A joint pressed against its stop reads a little past it (the simulator's joint limits are soft: under
# 0.1 mrad past it, seen after a pick whose wrist ended at its limit); joints that far past are the limit.
LIMIT_SLACK_RAD = 1e-3


def _within_limits(q: np.ndarray) -> np.ndarray:
    """Observed joints ``q`` (7,) with those within :data:`LIMIT_SLACK_RAD` past a Panda limit put on it."""
    from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER

    if q.shape != JOINT_LOWER.shape:
        return q
    near = (q > JOINT_LOWER - LIMIT_SLACK_RAD) & (q < JOINT_UPPER + LIMIT_SLACK_RAD)
    return np.where(near, np.clip(q, JOINT_LOWER, JOINT_UPPER), q)


def _held_object(problem: Any) -> str | None:
    """The object the init says the hand holds (``(holding obj g)``), or None."""
    from nodtamp.planning.domain import HOLDING

    held = [a[1] for a in problem.init if a[0] == HOLDING and len(a) > 1]
    return held[0] if held else None


def _perceive(obs: Any, settings: SolveSettings, seed: int, prior_clouds: Any) -> dict[str, Any]:
    """The observed clouds; with ``prior_clouds`` (name -> PointCloud), an object no camera sees now
    takes its cloud from there (``ObjectNotVisibleError`` when it has none)."""
    from nodtamp.perception import ObjectNotVisibleError, segment_point_clouds

    kw = {"noise_sigma_m": settings.noise_sigma_m, "rng": np.random.default_rng(seed)}
    try:
        return segment_point_clouds(obs, settings.n_points, **kw)
    except ObjectNotVisibleError as e:
        if not prior_clouds or e.object_name not in prior_clouds:
            raise
    kw["rng"] = np.random.default_rng(seed)
    clouds = segment_point_clouds(obs, settings.n_points, skip_missing=True, **kw)
    for name in obs.masks:
        if name not in clouds:
            if name not in prior_clouds:
                return segment_point_clouds(obs, settings.n_points, names=[name], **kw)  # raises, naming it
            clouds[name] = prior_clouds[name]
    return clouds


def solve(
    problem: Any,
    *,
    seed: int = 0,
    method: str | Method = "ours",
    settings: SolveSettings | None = None,
    library: Any = None,
    backend: Any = None,
    backend_factory: BackendFactory | None = None,
    model_provider: Any = None,
    prior_clouds: Any = None,
    believed_clouds: Any = None,
) -> Solution:
    """Plan ``problem`` (a ``nodtamp.planning.Problem`` or a path to its PDDL file) in its scene drawn
    with ``seed``.

    Args:
        method: a name in ``METHODS`` or a ``Method``.
        settings: ``SolveSettings``.
        library: a ``SkillLibrary`` (default: built from the problem's domain).
        backend: an existing backend to observe and later execute in.
        backend_factory: ``(problem, seed) -> backend``, used when ``backend`` is None (``nodtamp.solve``
            passes the problem's simulated scene, ``nodtamp.tasks.make_backend``).
        model_provider: category -> NDF model (default: the shipped weights).
        prior_clouds: name -> ``PointCloud`` seen earlier, for objects no camera sees now (a mug stowed
            in a cabinet, when replanning); without it such an object is ``NOT_VISIBLE``.
        believed_clouds: name -> ``PointCloud`` taken instead of what the cameras see now (a held object as
            the plan carried it from where it was seen whole: in the hand the fingers hide part of it).

    Returns a :class:`Solution`; planning failures (and an object no camera sees) are statuses, not
    exceptions.
    """
    from nodtamp.perception import ObjectNotVisibleError
    from nodtamp.planning.problem import load_problem
    from nodtamp.planning.refine import refine_plan
    from nodtamp.planning.replanning import ClosedLoop
    from nodtamp.planning.skeleton import NoSkeletonError, SkeletonGenerator
    from nodtamp.skills import SkillLibrary
    from nodtamp.skills.baselines import adapt_with

    t_start = time.perf_counter()
    method = get_method(method)
    if backend is None and backend_factory is None:
        raise NodTampError(
            "solve needs a backend: pass backend= (one to observe and execute in) or backend_factory= "
            "((problem, seed) -> backend), or call nodtamp.solve, which builds the problem's simulated scene"
        )
    settings = settings or SolveSettings()
    adapt_settings = _adapt_settings(method, settings, seed)
    if isinstance(problem, (str, Path)):
        problem = load_problem(problem)
    timer = StageTimer()
    messages: list[str] = []
    if library is None:
        library = SkillLibrary.from_domain(problem.domain_dir, model_provider=model_provider)
    if backend is None:
        backend = backend_factory(problem, seed)

    def replan(observed: Any, seen: Any, believed: Any = None) -> Solution:
        return solve(
            observed,
            believed_clouds=believed,
            seed=seed,
            method=method,
            settings=settings,
            library=library,
            backend=backend,
            model_provider=model_provider,
            prior_clouds=seen,
        )

    c = adapt_settings.corrections
    closed_loop = ClosedLoop(
        replan, settings.n_points, settings.noise_sigma_m, settings.lift_m, int(seed),
        in_hand=c if c.in_hand_registration else None,
        placed_target=c if c.placed_target_registration else None,
    )

    def finish(status: Status, plan: Plan | None = None, **info: Any) -> Solution:
        timer.t["planning_total"] = time.perf_counter() - t_start
        for k in STAGES:
            timer.t.setdefault(k, 0.0)
        return Solution(
            status, plan, dict(timer.t), tuple(messages), method, int(seed), problem, backend, info, closed_loop
        )

    # Perception.
    t0 = time.perf_counter()
    obs = backend.observe()
    try:
        clouds = _perceive(obs, settings, seed, prior_clouds)
        clouds.update(believed_clouds or {})
    except ObjectNotVisibleError as e:
        timer.add("perception", time.perf_counter() - t0)
        messages.append(str(e))
        return finish(Status.NOT_VISIBLE)
    q_start = _within_limits(np.asarray(obs.joint_positions, dtype=float))
    timer.add("perception", time.perf_counter() - t0)

    # Skeletons, bound lazily; what cannot be bound is blocked and the next skeleton is asked for.
    t0 = time.perf_counter()
    try:
        gen = SkeletonGenerator(problem.domain, problem, planner=settings.planner)
    except NoSkeletonError as e:
        timer.add("skeleton", time.perf_counter() - t0)
        messages.append(str(e))
        return finish(Status.NO_SKELETON)
    timer.add("skeleton", time.perf_counter() - t0)
    adapt = functools.partial(
        adapt_with, method.adaptation.value, model_provider=model_provider, settings=adapt_settings
    )
    refine_settings = _refine_settings(method, settings, adapt_settings)

    held = _held_object(problem)

    def refine(skeleton: Any, binding: Any, refine_settings: Any = refine_settings) -> tuple[Status, Plan, Any]:
        refinement = refine_plan(skeleton, binding, clouds, q_start, adapt, refine_settings, timer, messages, seed,
                                 held=held, T_world_ee=obs.T_world_ee)
        return _status(refinement), Plan(skeleton, binding, refinement.steps), refinement.failure

    rng = np.random.default_rng(seed)
    last_status, last_plan = Status.NO_SKELETON, None
    swept: list[tuple[Any, Any, bool]] = []  # skeletons set aside: their set-points swept into a neighbour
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
        binding, blocked = _bind(skeleton, problem, library, method, rng)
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

        status, plan, failure = refine(skeleton, binding)
        if status is Status.SOLVED:
            return finish(Status.SOLVED, plan)
        last_status, last_plan = status, plan
        if failure.movable:
            gen.widen()  # another order of the same actions (the set-points' sweep hit a neighbour)
            swept.append((skeleton, binding, failure.cut_short))
        else:
            gen.block(failure.action)
    if swept and refine_settings.sweep_reorders:
        # Every order swept into a neighbour a later step moves, each given up at its first sweep: their
        # steps' next minima, which may keep clear of it, are tried now.
        for skeleton, binding, cut_short in swept:
            if not cut_short or time.perf_counter() - t_start > settings.timeout_s:
                continue
            messages.append("every order sweeps the arm into a neighbour; trying " + ", ".join(
                str(a) for a in skeleton.actions) + " with its steps' next minima")
            status, plan, _ = refine(skeleton, binding, dataclasses.replace(refine_settings, sweep_reorders=False))
            if status is Status.SOLVED:
                return finish(Status.SOLVED, plan)
            last_status, last_plan = status, plan
    if swept and time.perf_counter() - t_start <= settings.timeout_s:
        # No order keeps the set-points clear of the neighbours in the (voxel-conservative) planning scene,
        # which reaches up to a voxel beyond the surfaces: the first such skeleton is planned without the
        # sweep check, as the plan would be without it (measured: two mugs side by side whose every order
        # grazes the other mug by 0.3-1.6 mm in the scene, and the executed plan succeeds).
        skeleton, binding, _ = swept[0]
        messages.append("every order sweeps the arm into a neighbour; planning the first without the sweep check")
        status, plan, _ = refine(skeleton, binding, dataclasses.replace(refine_settings, sweep_check=False))
        if status is Status.SOLVED:
            return finish(Status.SOLVED, plan)
        last_status, last_plan = status, plan
    if last_status is Status.NO_SKELETON and not any("skeleton" in m for m in messages):
        messages.append("no skeleton")
    return finish(last_status, last_plan)
