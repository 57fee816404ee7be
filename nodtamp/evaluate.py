"""Evaluation trials: one method on one task (or problem file) over seeded held-out scenes, as JSONL.

``run_trials`` plans and executes ``trials`` scenes (seed ``seed + i`` -> held-out instance set
``(seed + i) % 9`` and a layout drawn from the task's reset ranges), writes one JSON line per finished
trial, and on a rerun skips the trials already in the file (resume). ``workers > 1`` runs trials in a
local process pool; ``ray="auto"`` or ``ray="HOST:PORT"`` runs them as Ray tasks on a cluster (extra
``nodtamp[ray]``; one CPU per trial; every node needs this package and its problems folder at the same
path -- the driver sends the absolute problem path). The result of a trial depends only on its seed,
not on which executor or worker ran it (timings aside).

A trial line: ``task``, ``problem``, ``method``, ``seed``, ``objects`` (name -> instance name), ``status``
(the planner's), ``success`` (ground truth after execution), ``failure_stage`` (``skeleton``,
``binding``, ``adaptation``, ``motion``, ``timeout``, ``perception`` (an object no camera sees),
``execution``, ``error`` (the trial raised) or null), ``skeleton``, ``chosen_demos``, ``timings`` (planning
stages, ``execution``, ``total``), ``noise_cm``, ``messages``, ``corrections_used`` (per planned step: its
``action``, demo ``label`` and ``corrections``: name -> ``{"fired": bool, "taken": bool}``).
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

__all__ = ["PROBLEM_OF_TASK", "problem_path", "read_results", "run_trial", "run_trials"]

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
    task: str, method: str, seed: int, noise_cm: float = 0.0, gif: str | None = None, problem: str | None = None
) -> dict[str, Any]:
    """Plan and execute one trial; never raises for what happens in the trial: planning and execution
    failures are recorded, and so is an exception (``status`` ``ERROR``, ``failure_stage`` ``error``, the
    exception and its innermost frames in ``messages``) so that one crashing trial does not end a sweep.
    A problem file that does not load still raises. ``problem``: the problem file (default:
    ``problem_path(task)``, relative to the working directory)."""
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
        "noise_cm": float(noise_cm),
    }
    try:
        rec.update(_plan_and_execute(problem, method, seed, noise_cm, gif))
    except Exception as e:  # noqa: BLE001 -- any crash is this trial's result, the sweep goes on
        import traceback

        frames = traceback.format_exception(e)[-4:]
        rec.update(
            status="ERROR", success=False, failure_stage="error", skeleton=[], chosen_demos=[],
            timings={}, trajectory_poses=0,
            messages=[f"error: {type(e).__name__}: {e}", "".join(frames).strip()], cost_tables=[],
            corrections_used=[],
        )
    rec["timings"]["total"] = round(time.perf_counter() - t0, 3)
    return rec


def _make_backend(problem: Any, seed: int) -> Any:
    """The trial's simulated scene (the problem's layout for ``seed``) in a ``PyBulletBackend``."""
    from nodtamp.tasks import make_backend

    return make_backend(problem, seed)


def _plan_and_execute(problem: Any, method: str, seed: int, noise_cm: float, gif: str | None) -> dict[str, Any]:
    """The outcome fields of a trial line (everything but its identity)."""
    from nodtamp.solve import SolveSettings, solve

    settings = SolveSettings(noise_sigma_m=noise_cm / 100.0)
    backend = _make_backend(problem, seed)
    try:
        # The ground truth of the trial (which held-out instance each object is), for the trial line.
        objects = {name: o.instance.name for name, o in backend.world.objects.items()}
        sol = solve(problem, seed=seed, method=method, settings=settings, backend=backend)
    except BaseException:
        backend.close()  # the Solution that would own it was never made: close its PyBullet client here
        raise
    try:
        outcome = None
        t_exec = time.perf_counter()
        if sol.status is Status.SOLVED:
            outcome = sol.execute(gif=gif)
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
        corrections_used=d["corrections_used"],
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


def _run(args: tuple[str, str, int, float, str]) -> dict[str, Any]:
    task, method, seed, noise_cm, problem = args
    return run_trial(task, method, seed, noise_cm, problem=problem)


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """A TCP connection to the head node's HOST:PORT opens, or a clear error."""
    import socket

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise InvalidInputError("ray address", address, "'auto' (a running cluster) or HOST:PORT of a head node")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise InvalidInputError(
            "ray address", address, f"HOST:PORT of a running Ray head node (nothing answers there: {e})"
        ) from e


def _ray_results(todo: list[tuple[str, str, int, float, str]], address: str) -> Iterable[dict[str, Any]]:
    """Trials as Ray tasks (one CPU each) on the cluster at ``address``, yielded as they finish."""
    try:
        import ray
    except ImportError as e:
        raise InvalidInputError("ray", address, "an installed Ray: pip install 'nodtamp[ray]'") from e
    if not ray.is_initialized():
        if address != "auto":
            _check_reachable(address)  # Ray aborts the whole process when its GCS never answers
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise InvalidInputError(
                "ray address", address, f"'auto' (a running cluster) or HOST:PORT of a head node ({e})"
            ) from e
    task = ray.remote(num_cpus=1, max_retries=0)(_run)
    pending = [task.remote(a) for a in todo]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # an interrupted driver leaves no trials running
            ray.cancel(ref, force=True)


def run_trials(
    task: str,
    method: str,
    trials: int,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    workers: int = 1,
    noise_cm: float = 0.0,
    progress: bool = True,
    ray: str | None = None,
) -> list[dict[str, Any]]:
    """Run the trials not yet in ``out`` (JSONL, appended as they finish); returns all of this cell's lines.

    ``workers``: local processes; ``ray``: a Ray cluster address (``auto`` or ``HOST:PORT``) to run the
    trials on instead (``workers`` is then unused: the cluster's CPUs set the parallelism)."""
    from tqdm import tqdm

    get_method(method)
    problem = str(problem_path(task).resolve())
    if trials < 1 or workers < 1:
        raise InvalidInputError("trials/workers", (trials, workers), "integers >= 1")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def key(r: dict[str, Any]) -> tuple:
        return (r["task"], r["method"], int(r["seed"]), float(r.get("noise_cm", 0.0)))

    done = {key(r) for r in read_results(out)}
    todo = [
        (task, method, seed + i, float(noise_cm), problem)
        for i in range(trials)
        if (task, method, seed + i, float(noise_cm)) not in done
    ]
    bar = tqdm(total=trials, initial=trials - len(todo), desc=f"{task} {method}", disable=not progress)
    results: Iterable[dict[str, Any]]
    pool = None
    if ray is not None:
        results = _ray_results(todo, ray) if todo else iter(())
    elif workers == 1:
        results = (_run(a) for a in todo)
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_run, todo)
    try:
        with out.open("a") as f:
            for r in results:
                f.write(json.dumps(r) + "\n")
                f.flush()
                bar.update(1)
                bar.set_postfix(success=r["success"], status=r["status"])
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    mine = {(task, method, seed + i, float(noise_cm)) for i in range(trials)}
    return sorted((r for r in read_results(out) if key(r) in mine), key=lambda r: r["seed"])
