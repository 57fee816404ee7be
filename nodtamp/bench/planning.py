"""``nodtamp bench planning``: how long planning (not execution) takes, stage by stage.

For each seed, ``nodtamp.solve`` plans the problem (default TableClearHard's, from this checkout's
``problems/``) in its drawn scene with the given number of torch threads and nothing is executed.
Figures (JSON keys):

* ``problem``, ``threads``, ``seeds``;
* ``trials``: one entry per seed: ``seed``, ``status``, ``chosen_demos`` and ``timings`` (seconds:
  perception, skeleton, reasoning, adaptation, motion, planning_total);
* ``planning_total_s.{median,max}`` over all seeds, and ``solved_planning_total_s.{median,max}`` over the
  seeds whose planning ended SOLVED (a failed plan may stop early or try several skeletons);
* ``stage_median_s.<stage>``.

Run it on an otherwise idle machine: the figures are wall-clock seconds.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from nodtamp.bench.paths import bench_problem
from nodtamp.errors import InvalidInputError
from nodtamp.plan import Status
from nodtamp.planning.problem import load_problem
from nodtamp.solve import solve
from nodtamp.tasks import make_backend

__all__ = ["STAGES", "run_planning_benchmark"]

STAGES = ("perception", "skeleton", "reasoning", "adaptation", "motion", "planning_total")


def _summary(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "max": None}
    return {"median": round(float(np.median(values)), 3), "max": round(float(np.max(values)), 3)}


def run_planning_benchmark(
    problem: str | os.PathLike[str] = "TableClearHard",
    seeds: int = 4,
    threads: int = 2,
    json_path: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Plan ``problem`` (a benchmark task name or a ``.pddl`` path) for seeds 0..seeds-1 with ``threads`` torch
    threads; print and return the figures."""
    if int(seeds) < 1 or int(threads) < 1:
        raise InvalidInputError("seeds/threads", (seeds, threads), "integers >= 1")
    torch.set_num_threads(int(threads))
    prob = load_problem(bench_problem(problem))
    trials = []
    for seed in tqdm(range(int(seeds)), desc=f"planning {prob.name}", disable=not progress):
        sol = solve(prob, seed=seed, backend_factory=make_backend)
        try:
            d = sol.to_dict()
        finally:
            sol.close()
        trials.append(
            {
                "seed": seed,
                "status": d["status"],
                "chosen_demos": d["chosen_demos"],
                "timings": {k: round(float(d["timings"].get(k, 0.0)), 3) for k in STAGES},
            }
        )
    totals = [t["timings"]["planning_total"] for t in trials]
    solved = [t["timings"]["planning_total"] for t in trials if t["status"] == Status.SOLVED.value]
    figures = {
        "problem": str(problem),
        "threads": int(threads),
        "seeds": int(seeds),
        "trials": trials,
        "planning_total_s": _summary(totals),
        "solved_planning_total_s": _summary(solved),
        "stage_median_s": {k: round(float(np.median([t["timings"][k] for t in trials])), 3) for k in STAGES},
    }
    print(f"{prob.name}: planning with {threads} torch thread(s), seeds 0-{int(seeds) - 1}")
    for t in trials:
        stages = ", ".join(f"{k} {t['timings'][k]:.2f}" for k in STAGES)
        print(f"  seed {t['seed']}: {t['status']}; {stages}")
    s = figures["planning_total_s"]
    print(f"  planning_total median {s['median']:.2f} s, max {s['max']:.2f} s")
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(figures, indent=1) + "\n")
        print(f"wrote {json_path}")
    return figures
