"""Where a placed target stands, against where the plan left it: the figures behind
``placed_target_registration`` (:mod:`nodtamp.perception.belief_fit`).

For each seed: plan ``problems/tool_hang.pddl`` with ``ours``, run every skill before the hang (the frame's
pick and insertion, the tool's pick) one by one as the closed loop runs them, observe, and register the
frame's cloud as the plan believed it at the hang (``PlanStep.info["target_cloud"]``) onto the one seen
now -- with the co-visible parts only (``covisible``, the closed loop's fit) and with the whole clouds.
``before_median_mm``: how far the believed cloud's points are from where they truly are (the simulator's
frame pose, the plan's motion of the frame since it was seen); ``after_median_mm`` /
``whole_after_median_mm``: the same after each fit. Ground truth judges here only.

    python -m nodtamp.bench.placed_target --seed 200 --trials 8 [--facing-min-cos 0.2]
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

__all__ = ["main", "measure_placed_target"]

PROBLEM = "problems/tool_hang.pddl"


def _median_mm(a: np.ndarray, b: np.ndarray) -> float:
    return round(float(np.median(np.linalg.norm(a - b, axis=1))) * 1000.0, 2)


def measure_placed_target(
    seed: int, problem_file: str = PROBLEM, target: str = "frame", facing_min_cos: float | None = None
) -> dict[str, Any]:
    """One seed's figures (see the module docstring); ``status`` when no plan was found. ``facing_min_cos``:
    the co-visible parts' facing cosine (default the closed loop's, ``belief_fit.FACING_MIN_COS``)."""
    from nodtamp.evaluate import _make_backend, _make_scene
    from nodtamp.perception import segment_point_clouds
    from nodtamp.perception.belief_fit import FACING_MIN_COS, register_belief
    from nodtamp.planning.problem import load_problem
    from nodtamp.solve import solve

    problem = load_problem(problem_file)
    scene = _make_scene(problem, seed)
    backend = _make_backend(problem, seed, scene=scene)
    T_world_obj0 = backend.world.get_pose(target)
    sol = solve(problem, seed=seed, backend=backend)
    try:
        if sol.status.value != "SOLVED":
            return {"seed": seed, "status": sol.status.value}
        steps = sol.plan.steps
        k = next(i for i, s in enumerate(steps) if s.info.get("target") == target and "target_cloud" in s.info)
        for s in steps[:k]:
            backend.execute(list(s.commands), check_goal=False, settle_s=0.0)
        obs = backend.observe()
        seen = np.asarray(segment_point_clouds(obs, 2000, rng=seed + 1)[target].points, dtype=float)
        believed = np.asarray(steps[k].info["target_cloud"].points, dtype=float)
        M = np.asarray(steps[k].info["target_motion"], dtype=float)
        cameras = np.array([f.T_world_camera[:3, 3] for f in obs.frames], dtype=float)
        cos = FACING_MIN_COS if facing_min_cos is None else float(facing_min_cos)
        fit, corrected = register_belief(believed, seen, T_then_now=M, cameras=cameras, facing_min_cos=cos)
        whole_fit, whole = register_belief(believed, seen)
        # The truth moves the believed cloud to where the object is: T_world_obj_now @ inv(believed pose).
        E = backend.world.get_pose(target) @ np.linalg.inv(M @ T_world_obj0)
        truth = believed @ E[:3, :3].T + E[:3, 3]
        return {
            "seed": seed,
            "status": "SOLVED",
            "step": steps[k].action,
            "before_median_mm": _median_mm(believed, truth),
            "after_median_mm": _median_mm(corrected, truth),
            "whole_after_median_mm": _median_mm(whole, truth),
            "believed": fit.believed,
            "whole_believed": whole_fit.believed,
            "fit_shift_median_mm": round(fit.shift_median_m * 1000.0, 2),
        }
    finally:
        sol.close()


def main(argv: list[str] | None = None) -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(prog="python -m nodtamp.bench.placed_target",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=200, help="first development seed")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--facing-min-cos", type=float, default=None,
                    help="facing cosine of the co-visible parts (default: the closed loop's)")
    args = ap.parse_args(argv)
    if args.facing_min_cos is not None and not -1.0 <= args.facing_min_cos < 1.0:
        ap.error(f"--facing-min-cos {args.facing_min_cos}: expected a cosine in [-1, 1)")
    from nodtamp.evaluate import trial_seeds

    seeds = trial_seeds(args.trials, "dev", args.seed)
    rows = [measure_placed_target(s, facing_min_cos=args.facing_min_cos) for s in tqdm(seeds, desc="placed target")]
    for r in rows:
        print(json.dumps(r))
    ok = [r for r in rows if r["status"] == "SOLVED"]
    if ok:
        summary = {key: round(float(np.median([r[key] for r in ok])), 2)
                   for key in ("before_median_mm", "after_median_mm", "whole_after_median_mm")}
        print(json.dumps({"median_over_seeds": summary, "solved": len(ok), "trials": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
