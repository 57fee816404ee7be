"""Motion queries in the planning scene: straight joint-space lines, RRT-Connect plans, IK goals.

Planning (:meth:`PlanningScene.plan`)
    Start and goal are checked first (a failure names the colliding pairs). If the straight joint-space
    line is valid it is returned; otherwise OMPL RRT-Connect (``nodtamp.planning.motion.rrt``, fed this
    scene's validity test) plans in the 7-D box of the Panda's joint limits with a discrete motion
    validator whose step is ``resolution_rad`` (L2 norm over the joints, so every joint moves at most
    that much between checks; default 0.02 rad = 1.15 deg), then OMPL's ``PathSimplifier``, then the
    densely interpolated result is re-checked at half that step; if the smoothed path fails that check
    the shortcut one, then the raw RRT-Connect path, is returned instead.

Determinism: a query repeats exactly for the same seed and scene (see ``nodtamp.planning.motion.rrt``;
checked by the tests).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.planning.motion.collision_scene import CollisionScene
from nodtamp.planning.motion.records import (
    _FINAL_CHECK_FRACTION,
    _NO_PATH,
    DEFAULT_RESOLUTION_RAD,
    SCENE_ATTACHMENT,
    MotionResult,
    _describe,
    interpolate_path,
)
from nodtamp.planning.motion.rrt import RRTOutcome, rrt_connect
from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER

__all__ = ["PlanningScene"]


class PlanningScene(CollisionScene):
    """A :class:`~nodtamp.planning.motion.collision_scene.CollisionScene` with motion queries: straight
    lines, RRT-Connect plans between joint configurations and to TCP poses, IK candidates (arguments of
    the constructor and :meth:`from_observation` as there)."""

    # ----------------------------------------------------------------------------------------- inputs

    def _check_goals(self, q_goal: object) -> np.ndarray:
        a = np.asarray(q_goal, dtype=float)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 7 or len(a) == 0:
            raise InvalidInputError("q_goal", f"array of shape {np.shape(q_goal)}", "shape (7,) or (K, 7), K >= 1")
        return np.stack([self._check_q(f"q_goal[{i}]", g) for i, g in enumerate(a)])

    # ----------------------------------------------------------------------------------------- lines

    def straight_line(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        *,
        check: bool = True,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        resolution_rad: float = DEFAULT_RESOLUTION_RAD,
    ) -> MotionResult:
        """Linear joint interpolation instead of planning (the "o-mp" ablation).

        With ``check`` the line is collision-checked every ``resolution_rad`` (success False, naming the
        first collision, when it hits something); without, it is returned as is (success True)."""
        t0 = time.perf_counter()
        qs, qg = self._check_q("q_start", q_start), self._check_q("q_goal", q_goal)
        path = np.stack([qs, qg])
        if not check:
            return MotionResult(True, path, time.perf_counter() - t0, 0, "straight line (unchecked)", 0)
        with self._querying(attached, ignore, margin) as query:
            for q in interpolate_path(path, resolution_rad):
                if not query.valid(q):
                    msg = "straight line in collision " + _describe(query.collisions(q))
                    return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg)
            return MotionResult(True, path, time.perf_counter() - t0, query.n_checks, "straight line", 0)

    def straight_line_valid(self, q_start: np.ndarray, q_goal: np.ndarray, **kwargs: object) -> bool:
        """The joint-space line ``q_start`` -> ``q_goal`` is collision-free (see :meth:`straight_line`)."""
        return self.straight_line(q_start, q_goal, check=True, **kwargs).success  # type: ignore[arg-type]

    # ----------------------------------------------------------------------------------------- planning

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        *,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        timeout_s: float = 5.0,
        seed: int | None = 0,
        resolution_rad: float = DEFAULT_RESOLUTION_RAD,
        simplify: bool = True,
        try_straight_line: bool = True,
    ) -> MotionResult:
        """A collision-free joint path from ``q_start`` (7,) to ``q_goal`` (7,) or to any of several goals
        (K, 7) (tried in the given order by RRT-Connect's goal sampling).

        Args:
            attached, ignore, margin: as in :meth:`is_valid`.
            timeout_s: RRT-Connect's time budget (seconds); simplification runs to convergence after it.
            seed: seeds OMPL (the same seed and scene give the same path); None leaves OMPL unseeded.
            resolution_rad: the motion validator's step (L2 norm over the joints, radians).
            simplify: run OMPL's path simplifier on the RRT-Connect path.
            try_straight_line: return the joint-space line to the first valid goal if it is collision-free.

        Returns: a :class:`MotionResult` (never raises for "no path"; bad inputs raise
        ``InvalidInputError`` / ``UnknownNameError``).
        """
        t0 = time.perf_counter()
        qs = self._check_q("q_start", q_start)
        goals = self._check_goals(q_goal)
        if not (np.isfinite(timeout_s) and timeout_s > 0):
            raise InvalidInputError("timeout_s", timeout_s, "a time budget > 0 (seconds)")
        if not (np.isfinite(resolution_rad) and 1e-4 <= resolution_rad <= 0.5):
            raise InvalidInputError("resolution_rad", resolution_rad, "a step in [1e-4, 0.5] radians")
        timings: dict[str, float] = {}
        with self._querying(attached, ignore, margin) as query:

            def fail(msg: str) -> MotionResult:
                return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg, -1, timings)

            if not query.valid(qs):
                return fail("start in collision " + _describe(query.collisions(qs)))
            ok_goals = [i for i, g in enumerate(goals) if query.valid(g)]
            if not ok_goals:
                what = "goal" if len(goals) == 1 else f"all {len(goals)} goals"
                return fail(f"{what} in collision " + _describe(query.collisions(goals[0])))
            if try_straight_line:
                g = ok_goals[0]
                if query.motion_valid(qs, goals[g], resolution_rad):
                    path = np.stack([qs, goals[g]])
                    return MotionResult(
                        True, path, time.perf_counter() - t0, query.n_checks, "straight line", g, timings
                    )
            step = resolution_rad * _FINAL_CHECK_FRACTION
            res = rrt_connect(
                query.valid,
                lambda path: query.path_valid(path, step),
                qs,
                goals[ok_goals],
                JOINT_LOWER,
                JOINT_UPPER,
                resolution=resolution_rad,
                timeout_s=timeout_s,
                seed=seed,
                simplify=simplify,
            )
            timings.update(res.timings)
            if res.outcome is RRTOutcome.NO_PATH:
                return fail(
                    f"RRTConnect found no path in {timeout_s:.2f} s ({res.ompl_status}, "
                    f"{query.n_checks} validity checks)"
                )
            if res.outcome is RRTOutcome.RECHECK_FAILED:
                return fail(f"RRTConnect path failed the final re-check at {step:.4f} rad")
            how = res.message
            if res.n_rejected:
                how += f" (more simplified paths failed the re-check at {step:.3f} rad)"
            g = ok_goals[res.goal_index]
            return MotionResult(True, res.path, time.perf_counter() - t0, query.n_checks, how, g, timings)

    def _iter_ik(
        self, T: np.ndarray, seed: np.ndarray, n_attempts: int, gen: np.random.Generator
    ) -> Iterator[np.ndarray]:
        sols: list[np.ndarray] = []
        for k in range(int(n_attempts)):
            start = seed if k == 0 else gen.uniform(JOINT_LOWER, JOINT_UPPER)
            res = self.kinematics.ik(T, start, n_random=0)
            if res.success and all(np.abs(res.q - s).max() > 0.05 for s in sols):
                sols.append(res.q)
                yield res.q

    def ik_candidates(
        self,
        T_world_ee: np.ndarray,
        q_seed: np.ndarray,
        *,
        n_attempts: int = 6,
        rng: np.random.Generator | int | None = 0,
    ) -> np.ndarray:
        """Distinct IK solutions (K, 7) for the TCP pose ``T_world_ee`` (4, 4), nearest to ``q_seed`` first
        (K = 0 when unreachable). The first attempt starts at ``q_seed``, the others at random
        configurations drawn from ``rng`` (each attempt also tries ``HOME_JOINTS``)."""
        T = self._pose("T_world_ee", T_world_ee)
        seed = self._check_q("q_seed", q_seed)
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        sols = list(self._iter_ik(T, seed, n_attempts, gen))
        if not sols:
            return np.zeros((0, 7))
        out = np.stack(sols)
        return out[np.argsort(np.linalg.norm(out - seed, axis=1), kind="stable")]

    def plan_to_pose(
        self,
        q_start: np.ndarray,
        T_world_ee_goal: np.ndarray,
        *,
        n_ik_attempts: int = 8,
        max_goals: int = 1,
        attached: object = SCENE_ATTACHMENT,
        ignore: Iterable[str] = (),
        margin: float = 0.0,
        **plan_kwargs: object,
    ) -> MotionResult:
        """Plan from ``q_start`` (7,) to the TCP pose ``T_world_ee_goal`` (4, 4).

        IK attempts (the first from ``q_start``, the others from random starts seeded with
        ``plan_kwargs["seed"]``, at most ``n_ik_attempts``) run until ``max_goals`` distinct collision-free
        solutions are found; those, nearest to the start first, are the goals of :meth:`plan`
        (``goal_index`` indexes them). ``plan_kwargs`` go to :meth:`plan`; ``timings["ik_s"]`` is the IK time.
        """
        t0 = time.perf_counter()
        qs = self._check_q("q_start", q_start)
        T = self._pose("T_world_ee_goal", T_world_ee_goal)
        if int(max_goals) < 1:
            raise InvalidInputError("max_goals", max_goals, "a number of goals >= 1")
        seed = plan_kwargs.get("seed", 0)
        gen = np.random.default_rng(None if seed is None else int(seed))  # type: ignore[call-overload]
        n_found = 0
        with self._querying(attached, ignore, margin) as query:
            free: list[np.ndarray] = []
            first_hit: np.ndarray | None = None
            for q in self._iter_ik(T, qs, n_ik_attempts, gen):
                n_found += 1
                if query.valid(q):
                    free.append(q)
                    if len(free) >= int(max_goals):
                        break
                elif first_hit is None:
                    first_hit = q
            t_ik = time.perf_counter() - t0
            n_pre = query.n_checks
            if not free:
                if first_hit is None:
                    msg = f"no IK solution for the goal pose in {n_ik_attempts} attempts"
                else:
                    msg = f"all {n_found} IK solutions of the goal pose in collision " + _describe(
                        query.collisions(first_hit)
                    )
                return MotionResult(False, _NO_PATH, time.perf_counter() - t0, query.n_checks, msg, -1, {"ik_s": t_ik})
        goals = np.stack(free)
        goals = goals[np.argsort(np.linalg.norm(goals - qs, axis=1), kind="stable")]
        res = self.plan(qs, goals, attached=attached, ignore=ignore, margin=margin, **plan_kwargs)  # type: ignore[arg-type]
        timings = {**res.timings, "ik_s": t_ik}
        return MotionResult(
            res.success,
            res.path,
            time.perf_counter() - t0,
            res.n_validity_checks + n_pre,
            res.message,
            res.goal_index,
            timings,
        )
