"""OMPL RRT-Connect over plain callables: a planner that knows no simulator.

:func:`rrt_connect` plans in the box ``[lower, upper]`` of a D-dimensional configuration space with a
state validity test ``is_valid(q)`` (q: D floats) and OMPL's discrete motion validator, whose step is
``resolution`` (L2 norm over the coordinates, so every coordinate moves at most that much between
checks). The raw path is then simplified by OMPL's ``PathSimplifier`` (rope shortcuts and vertex
reduction, then B-spline smoothing and collapsing close vertices, one deterministic pass each), and the
most simplified candidate that passes ``path_valid(path)`` (a dense re-check supplied by the caller) is
returned; if the smoothed path fails it, the shortcut one, then the raw RRT-Connect path, is tried.
The caller (``nodtamp.planning.motion.scene.PlanningScene``) supplies the collision checks.

Determinism: OMPL's random generators are seeded through ``ompl.util.RNG.setSeed`` before any OMPL
object of a query is created, so a query repeats exactly for the same seed and validity test. The seed
is process-global OMPL state: do not plan from several threads at once.
"""

from __future__ import annotations

import contextlib
import enum
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

__all__ = ["RRTOutcome", "RRTResult", "rrt_connect"]


class RRTOutcome(enum.Enum):
    """How an :func:`rrt_connect` query ended."""

    SOLVED = "solved"
    NO_PATH = "no path"  # no exact solution within the time budget
    RECHECK_FAILED = "re-check failed"  # every candidate path failed ``path_valid``


@dataclass(frozen=True, eq=False)
class RRTResult:
    """Outcome of :func:`rrt_connect`.

    Fields:
        outcome: solved, or why not.
        path: (M, D) waypoints from the start to the reached goal, ends exact, within the bounds
            ((0, D) unless solved).
        goal_index: which of the query's goals the path reaches (-1 unless solved).
        message: how the path was made (``"RRTConnect, 12 -> 4 waypoints (shortcut + smoothed)"``).
        n_rejected: more simplified candidates that failed ``path_valid`` before the returned one.
        ompl_status: OMPL's planner status (``"Exact solution"``, ``"Timeout"``, ...).
        timings: seconds per stage (``"solve_s"``, ``"simplify_s"``, ``"check_s"``), in that order.
    """

    outcome: RRTOutcome
    path: np.ndarray
    goal_index: int = -1
    message: str = ""
    n_rejected: int = 0
    ompl_status: str = ""
    timings: Mapping[str, float] = field(default_factory=dict)

    @property
    def solved(self) -> bool:
        return self.outcome is RRTOutcome.SOLVED


def rrt_connect(
    is_valid: Callable[[Sequence[float]], bool],
    path_valid: Callable[[np.ndarray], bool],
    q_start: np.ndarray,
    q_goals: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    resolution: float,
    timeout_s: float,
    seed: int | None = 0,
    simplify: bool = True,
) -> RRTResult:
    """Plan from ``q_start`` (D,) to any of ``q_goals`` (K, D) with OMPL RRT-Connect (see the module docstring).

    Args:
        is_valid: state validity test of one configuration (a list of D floats).
        path_valid: the final re-check of a candidate path (M, D) (ends exact, clipped to the bounds).
        q_start: a valid start; q_goals: valid goals, added to OMPL's goal states in this order.
        lower, upper: (D,) the box of the configuration space.
        resolution: the discrete motion validator's step (L2 norm over the coordinates).
        timeout_s: RRT-Connect's time budget (seconds); simplification runs after it.
        seed: seeds OMPL (the same seed and validity test give the same path); None leaves OMPL unseeded.
        simplify: run OMPL's path simplifier on the RRT-Connect path.
    """
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    dim = len(lo)
    no_path = np.zeros((0, dim))
    timings: dict[str, float] = {}
    with _ompl_seeded(seed):
        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        for j in range(dim):
            bounds.setLow(j, float(lo[j]))
            bounds.setHigh(j, float(hi[j]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(lambda s: is_valid([s[i] for i in range(dim)]))
        si.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
        si.setup()

        def state(q: np.ndarray) -> ob.State:
            s = space.allocState()
            for i in range(dim):
                s[i] = float(q[i])
            return s

        pdef = ob.ProblemDefinition(si)
        pdef.addStartState(state(q_start))
        goal = ob.GoalStates(si)
        for g in q_goals:
            goal.addState(state(g))
        pdef.setGoal(goal)
        planner = og.RRTConnect(si)
        planner.setProblemDefinition(pdef)
        planner.setup()
        t1 = time.perf_counter()
        status = planner.solve(float(timeout_s))
        timings["solve_s"] = time.perf_counter() - t1
        if not pdef.hasExactSolution():
            return RRTResult(RRTOutcome.NO_PATH, no_path, ompl_status=status.asString(), timings=timings)
        path = pdef.getSolutionPath()
        raw = _states(path, dim)
        candidates = [(raw, f"RRTConnect, {len(raw)} waypoints")]
        if simplify:
            t1 = time.perf_counter()
            candidates = _simplify(og.PathSimplifier(si), path, dim) + candidates
            timings["simplify_s"] = time.perf_counter() - t1
    # Exact ends, bounds respected; the most simplified candidate passing the dense re-check wins.
    t1 = time.perf_counter()
    reached = int(np.argmin([np.linalg.norm(raw[-1] - g) for g in q_goals]))
    chosen: tuple[int, np.ndarray, str] | None = None
    for k, (cand, how) in enumerate(candidates):
        cand = np.clip(cand, lo, hi)
        cand[0], cand[-1] = q_start, q_goals[reached]
        if path_valid(cand):
            chosen = (k, cand, how)
            break
    timings["check_s"] = time.perf_counter() - t1
    if chosen is None:
        return RRTResult(RRTOutcome.RECHECK_FAILED, no_path, ompl_status=status.asString(), timings=timings)
    k, cand, how = chosen
    return RRTResult(RRTOutcome.SOLVED, cand, reached, how, k, status.asString(), timings)


@contextlib.contextmanager
def _ompl_seeded(seed: int | None) -> Iterator[None]:
    """Seed OMPL's process-wide random generators (silencing its "already started" message: the seed
    generator is re-seeded nonetheless, so what is created afterwards repeats); OMPL logs warnings and
    errors only inside the block."""
    level = ou.getLogLevel()
    try:
        if seed is not None:
            ou.setLogLevel(ou.LOG_NONE)
            ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)  # OMPL ignores seed 0
        ou.setLogLevel(ou.LOG_WARN if level.value < ou.LOG_WARN.value else level)  # no Info/Debug lines
        yield
    finally:
        ou.setLogLevel(level)


def _states(path: og.PathGeometric, dim: int) -> np.ndarray:
    """(M, dim) the states of an OMPL path."""
    return np.array([[s[i] for i in range(dim)] for s in path.getStates()])


def _simplify(simplifier: og.PathSimplifier, path: og.PathGeometric, dim: int) -> list[tuple[np.ndarray, str]]:
    """OMPL path simplification in place; returns the candidate paths, most simplified first.

    Shortcutting (rope shortcuts, then vertex reduction), then one round of B-spline smoothing and
    collapsing of close vertices (which shortcuts further between the smoothed vertices). One pass of
    each, no time-based loop, so a seeded query repeats."""
    n_raw = path.getStateCount()
    simplifier.ropeShortcutPath(path)
    simplifier.reduceVertices(path)
    shortcut = _states(path, dim)
    simplifier.smoothBSpline(path, 1)
    simplifier.collapseCloseVertices(path)
    smooth = _states(path, dim)
    return [
        (smooth, f"RRTConnect, {n_raw} -> {len(smooth)} waypoints (shortcut + smoothed)"),
        (shortcut, f"RRTConnect, {n_raw} -> {len(shortcut)} waypoints (shortcut)"),
    ]
