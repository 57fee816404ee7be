"""Evaluation trials: one method on one task (or problem file) over seeded held-out scenes, as JSONL.

Seed protocol: development seeds are 0-999 (:data:`DEV_SEEDS`), the report seeds the block of 20 after
them (:data:`REPORT_SEEDS`); every reported cell comes from the report seeds, and nothing is tuned on them.
``run_trials(..., split="report")`` runs the first ``trials`` report seeds; ``split="dev"`` (the default)
runs seeds ``seed .. seed + trials - 1`` and refuses a range that reaches into the report seeds
(:func:`trial_seeds`).

``run_trials`` plans and executes ``trials`` scenes (seed ``s`` -> held-out instance set ``s % 9`` and a
layout drawn from the task's reset ranges), writes one JSON line per finished trial, and on a rerun
skips the trials already in the file (resume). ``workers > 1`` runs trials in a local process pool;
``ray="auto"`` or ``ray="HOST:PORT"`` runs them as Ray tasks on a cluster (extra ``nodtamp[ray]``; one
CPU per trial; every node needs this package and its problems folder at the same path -- the driver
sends the absolute problem path). The result of a trial depends only on its seed, not on which executor
or worker ran it (timings aside).

A trial line: ``task``, ``problem``, ``method``, ``seed``, ``split`` (``dev`` or ``report``: the block of
the seed), ``objects`` (name -> instance name), ``status`` (the planner's), ``success`` (ground truth
after execution), ``failure_stage`` (``skeleton``, ``binding``, ``adaptation``, ``motion``, ``timeout``,
``perception`` (an object no camera sees), ``execution``, ``error`` (the trial raised) or null),
``skeleton``, ``chosen_demos``, ``timings`` (planning stages, ``execution``, ``total``), ``noise_cm``,
``messages``, ``layouts`` (the layout filter the scene was drawn under: ``all`` or ``reach``,
``nodtamp.tasks.layout.LayoutFilter``), ``corrections_used`` (per planned step: its ``action``, demo ``label`` and
``corrections``: name -> ``{"fired": bool, "taken": bool}``), ``layout_rejections`` (the scene's:
``tries`` = layouts drawn for the seed and, per check kind -- ``footprint``, ``reach``, ``approach``,
``other`` -- the drawn layouts it rejected; see ``nodtamp.tasks.layout``; null when the trial raised),
``execution`` (an executed open-loop plan: per skill, whether its commands ran, the held object after
it and the objects it moved by more than 1 mm, from ground truth: ``Solution.execution_record``),
``goal_details`` (the goal check's measured figures per goal atom, e.g. a peg's radial offset and depth in
its hole; null when nothing was executed).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.methods import get_method
from nodtamp.plan import Status

__all__ = [
    "DEV_SEEDS",
    "PROBLEM_OF_TASK",
    "REPORT_SEEDS",
    "SPLITS",
    "problem_path",
    "read_results",
    "run_trial",
    "run_trials",
    "seed_split",
    "trial_json",
    "trial_seeds",
]

#: Development seeds: tune, debug and try things on these.
DEV_SEEDS = range(0, 1000)
#: Report seeds: every results cell, nothing else.
REPORT_SEEDS = range(1000, 1020)
SPLITS = ("dev", "report")

PROBLEM_OF_TASK = {
    "MugPicking": "mug_picking.pddl",
    "MugInsertion": "mug_insertion.pddl",
    "TableClear": "table_clear.pddl",
    "TableClearHard": "table_clear_hard.pddl",
    "ToolHang": "tool_hang.pddl",
}

FAILURE_STAGE = {
    "NOT_VISIBLE": "perception",
    "NO_SKELETON": "skeleton",
    "NO_BINDING": "binding",
    "ADAPTATION_FAILED": "adaptation",
    "MOTION_FAILED": "motion",
    "TIMEOUT": "timeout",
}


def seed_split(seed: int) -> str:
    """``"report"`` for a seed of :data:`REPORT_SEEDS`, else ``"dev"``."""
    return "report" if int(seed) in REPORT_SEEDS else "dev"


def trial_seeds(trials: int, split: str = "dev", seed: int | None = None) -> list[int]:
    """The seeds of ``trials`` trials: the first ``trials`` of :data:`REPORT_SEEDS` for ``split="report"``
    (``seed`` must be None), else ``seed .. seed + trials - 1`` (``seed`` default 0), which must stay out
    of the report seeds."""
    if split not in SPLITS:
        raise UnknownNameError("seed split", split, SPLITS)
    if not isinstance(trials, int) or trials < 1:
        raise InvalidInputError("trials", trials, "an integer >= 1")
    first, last = REPORT_SEEDS[0], REPORT_SEEDS[-1]
    if split == "report":
        if seed is not None:
            raise InvalidInputError(
                "seed", seed, "no seed with split 'report' (its trials use the report seeds, the first N of them)"
            )
        if trials > len(REPORT_SEEDS):
            raise InvalidInputError("trials", trials, f"at most {len(REPORT_SEEDS)} with split 'report'")
        return list(REPORT_SEEDS[:trials])
    start = 0 if seed is None else int(seed)
    if start < 0:
        raise InvalidInputError("seed", start, "a development seed >= 0")
    seeds = list(range(start, start + trials))
    if any(s in REPORT_SEEDS for s in seeds):
        raise InvalidInputError(
            "seed", f"{start} with {trials} trials (seeds {start}..{seeds[-1]})",
            f"development seeds outside the report seeds {first}..{last} (use {DEV_SEEDS[0]}..{DEV_SEEDS[-1]}), "
            "or split 'report' (nodtamp eval --split report) for a reported cell",
        )
    return seeds


def problem_path(task: str, problems_dir: str | os.PathLike[str] = "problems") -> Path:
    """The problem file of a benchmark task name, or ``task`` itself when it is a ``.pddl`` path."""
    if str(task).endswith(".pddl"):
        p = Path(task)
    elif task in PROBLEM_OF_TASK:
        p = Path(problems_dir) / PROBLEM_OF_TASK[task]
    else:
        raise UnknownNameError("task", task, list(PROBLEM_OF_TASK) + ["<path>.pddl"])
    if not p.exists():
        raise InvalidInputError("problem file", str(p), "an existing problems/*.pddl file")
    return p


def run_trial(
    task: str, method: str, seed: int, noise_cm: float = 0.0, gif: str | None = None, problem: str | None = None,
    replan: int = 0, grasp_mode: str = "constraint", ndf_weights: str | None = None, layouts: str = "all",
) -> dict[str, Any]:
    """Plan and execute one trial; never raises for what happens in the trial: planning and execution
    failures are recorded, and so is an exception (``status`` ``ERROR``, ``failure_stage`` ``error``, the
    exception and its innermost frames in ``messages``) so that one crashing trial does not end a sweep.
    A problem file that does not load still raises. ``problem``: the problem file (default:
    ``problem_path(task)``, relative to the working directory). ``replan``: closed-loop replans allowed
    (``Solution.execute(replan=...)``; 0 = open loop). ``grasp_mode``: how the simulator holds grasps
    (``constraint`` or ``friction``, see ``nodtamp.sim.grasp``). ``ndf_weights``: a folder of descriptor-field
    weights to plan with instead of the shipped ones (categories it lacks use the shipped files).
    ``layouts``: which checks may reject the trial's layout (``all``, or ``reach``: footprints and reach
    only, ``nodtamp.tasks.layout.LayoutFilter``)."""
    import torch

    from nodtamp.planning.problem import load_problem

    torch.set_num_threads(1)  # trials run side by side on few cores
    t0 = time.perf_counter()
    problem = load_problem(problem or problem_path(task))
    rec: dict[str, Any] = {
        "commit": _commit(),
        "task": task,
        "problem": problem.name,
        "method": get_method(method).name,
        "seed": int(seed),
        "split": seed_split(seed),
        "noise_cm": float(noise_cm),
        "replan": int(replan),
        "grasp_mode": str(grasp_mode),
        "ndf_weights": None if ndf_weights is None else str(ndf_weights),
        "layouts": str(layouts),
    }
    try:
        rec.update(_plan_and_execute(problem, method, seed, noise_cm, gif, replan, grasp_mode, ndf_weights, layouts))
    except Exception as e:  # noqa: BLE001 -- any crash is this trial's result, the sweep goes on
        import traceback

        frames = traceback.format_exception(e)[-4:]
        rec.update(
            status="ERROR", success=False, failure_stage="error", skeleton=[], chosen_demos=[],
            timings={}, trajectory_poses=0,
            messages=[f"error: {type(e).__name__}: {e}", "".join(frames).strip()], cost_tables=[],
            corrections_used=[], layout_rejections=None, replans=[], effect_checks=[], execution=[], goal_details=None,
        )
    rec["timings"]["total"] = round(time.perf_counter() - t0, 3)
    return rec


def _make_scene(problem: Any, seed: int, layouts: str = "all") -> Any:
    """The trial's ground-truth scene: the problem's layout for ``seed``, drawn under the layout filter
    ``layouts`` (``nodtamp.tasks.layout.LayoutFilter``)."""
    from nodtamp.tasks import make_scene
    from nodtamp.tasks.layout import filtering

    with filtering(layouts):
        return make_scene(problem, seed)


def _make_backend(problem: Any, seed: int, scene: Any = None, grasp_mode: str = "constraint") -> Any:
    """The trial's simulated scene (``scene``, default the problem's layout for ``seed``) in a
    ``PyBulletBackend`` holding grasps by ``grasp_mode``."""
    from nodtamp.tasks.task import make_scene_backend

    return make_scene_backend(scene if scene is not None else _make_scene(problem, seed), grasp_mode=grasp_mode)


def _plan_and_execute(
    problem: Any, method: str, seed: int, noise_cm: float, gif: str | None, replan: int = 0,
    grasp_mode: str = "constraint", ndf_weights: str | None = None, layouts: str = "all",
) -> dict[str, Any]:
    """The outcome fields of a trial line (everything but its identity)."""
    from nodtamp.ndf.weights import folder_provider
    from nodtamp.solve import SolveSettings, solve

    settings = SolveSettings(noise_sigma_m=noise_cm / 100.0)
    scene = _make_scene(problem, seed, layouts)
    backend = _make_backend(problem, seed, scene=scene, grasp_mode=grasp_mode)
    try:
        # The ground truth of the trial (which held-out instance each object is), for the trial line.
        objects = {name: o.instance.name for name, o in backend.world.objects.items()}
        provider = None if ndf_weights is None else folder_provider(ndf_weights)
        sol = solve(problem, seed=seed, method=method, settings=settings, backend=backend, model_provider=provider)
    except BaseException:
        backend.close()  # the Solution that would own it was never made: close its PyBullet client here
        raise
    try:
        outcome = None
        t_exec = time.perf_counter()
        if sol.status is Status.SOLVED:
            outcome = sol.execute(gif=gif, replan=replan)
        exec_s = time.perf_counter() - t_exec
    finally:
        sol.close()
    d = sol.to_dict(outcome)
    success = bool(outcome is not None and outcome.success)
    return dict(
        objects=objects,
        status=d["status"],
        success=success,
        failure_stage=None if success else FAILURE_STAGE.get(sol.status.value, "execution"),
        skeleton=d["skeleton"],
        chosen_demos=d["chosen_demos"],
        timings={**d["timings"], "execution": round(exec_s, 3)},
        trajectory_poses=int(sum(len(s.adapted.T_world_ee) for s in sol.plan.steps)) if sol.plan else 0,
        messages=d["messages"] + d.get("outcome_messages", []),
        cost_tables=d.get("cost_tables", []),
        replans=d.get("replans", []),
        effect_checks=d.get("effect_checks", []),
        corrections_used=d["corrections_used"],
        layout_rejections=scene.meta.get("layout_rejections"),
        execution=d.get("execution", []),
        goal_details=d.get("goal_details"),
    )


def _commit() -> str | None:
    """The git commit of the code that ran the trial (None outside a checkout)."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _plain(o: Any) -> Any:
    """A numpy scalar or array as the Python value JSON can write (a goal check may measure in numpy)."""
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def trial_json(rec: dict[str, Any]) -> str:
    """One trial line: ``rec`` as JSON, numpy scalars and arrays written as plain numbers and lists."""
    return json.dumps(rec, default=_plain)


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The trial lines of a JSONL file (a truncated last line from an interrupted run is ignored)."""
    p = Path(path)
    if not p.exists():
        return []
    out = []
    for line in p.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def _run(args: tuple[str, str, int, float, str, int, str, str | None, str]) -> dict[str, Any]:
    task, method, seed, noise_cm, problem, replan, grasp_mode, ndf_weights, layouts = args
    return run_trial(task, method, seed, noise_cm, problem=problem, replan=replan, grasp_mode=grasp_mode,
                     ndf_weights=ndf_weights, layouts=layouts)


def run_trials(
    task: str,
    method: str,
    trials: int,
    out: str | os.PathLike[str],
    *,
    seed: int | None = None,
    split: str = "dev",
    workers: int = 1,
    noise_cm: float = 0.0,
    progress: bool = True,
    ray: str | None = None,
    replan: int = 0,
    grasp_mode: str = "constraint",
    ndf_weights: str | None = None,
    layouts: str = "all",
) -> list[dict[str, Any]]:
    """Run the trials not yet in ``out`` (JSONL, appended as they finish); returns all of this cell's lines.

    ``split`` / ``seed``: which seeds (:func:`trial_seeds`: ``dev`` runs ``seed`` (default 0) ..
    ``seed + trials - 1``, ``report`` the first ``trials`` report seeds). ``workers``: local processes;
    ``ray``: a Ray cluster address (``auto`` or ``HOST:PORT``) to run the trials on instead (``workers``
    is then unused: the cluster's CPUs set the parallelism). ``replan``: closed-loop replans per trial
    ``grasp_mode`` (``constraint`` / ``friction``) and ``layouts`` (``all`` / ``reach``) are part of a
    trial's identity, so such variants may share a file."""
    from tqdm import tqdm

    get_method(method)
    problem = str(problem_path(task).resolve())
    if workers < 1:
        raise InvalidInputError("workers", workers, "an integer >= 1")
    seeds = trial_seeds(trials, split, seed)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def key(r: dict[str, Any]) -> tuple:
        return (
            r["task"], r["method"], int(r["seed"]), float(r.get("noise_cm", 0.0)), int(r.get("replan", 0)),
            str(r.get("grasp_mode", "constraint")), r.get("ndf_weights"), str(r.get("layouts", "all")),
        )

    from nodtamp.sim.grasp import GraspMode

    try:
        grasp_mode = GraspMode(grasp_mode).value
    except ValueError:
        raise InvalidInputError("grasp mode", grasp_mode, [m.value for m in GraspMode]) from None
    if ndf_weights is not None:
        from nodtamp.ndf.weights import folder_provider

        folder_provider(ndf_weights)  # a bad folder fails here, not in every trial
        ndf_weights = str(ndf_weights)
    from nodtamp.tasks.layout import filtering

    layouts = filtering(layouts).which.value  # an unknown filter fails here, not in every trial
    variant = (float(noise_cm), int(replan), grasp_mode, ndf_weights, layouts)
    done = {key(r) for r in read_results(out)}
    todo = [(task, method, s, float(noise_cm), problem, int(replan), grasp_mode, ndf_weights, layouts)
            for s in seeds if (task, method, s, *variant) not in done]
    bar = tqdm(total=trials, initial=trials - len(todo), desc=f"{task} {method}", disable=not progress)
    results: Iterable[dict[str, Any]]
    pool = None
    if ray is not None:
        from nodtamp.ray_trials import ray_results

        results = ray_results(_run, todo, ray) if todo else iter(())
    elif workers == 1:
        results = (_run(a) for a in todo)
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_run, todo)
    try:
        with out.open("a") as f:
            for r in results:
                f.write(trial_json(r) + "\n")
                f.flush()
                bar.update(1)
                bar.set_postfix(success=r["success"], status=r["status"])
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    mine = {(task, method, s, *variant) for s in seeds}
    return sorted((r for r in read_results(out) if key(r) in mine), key=lambda r: r["seed"])
