"""Where a picked object sits in the hand, against the simulator's truth: the figures behind
``in_hand_registration`` (:mod:`nodtamp.perception.in_hand`).

For each seed: plan ``PROBLEM`` with ``ours``, run its first skill (a pick of ``OBJECT``), and compare the
object's cloud seen before the pick, carried by the hand from the planned grasp, with the true pose after
it (``before_max_mm``: the largest displacement of the carried cloud's points from where they truly are),
and after the in-hand fit (``after_max_mm``), with the fit's Chamfer gain and whether it is believed.
Ground truth judges here only, as in every benchmark.

    python -m nodtamp.bench.in_hand --problem problems/tool_hang_stage1.pddl --object frame --seed 320 --trials 8
    python -m nodtamp.bench.in_hand --problem problems/mug_picking.pddl --object mug --seed 400 --trials 10
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

__all__ = ["measure_in_hand", "main"]


def _truth_error_mm(points: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """(N,) mm: how far ``T_true`` (world) moves each point."""
    return np.linalg.norm(points @ T_true[:3, :3].T + T_true[:3, 3] - points, axis=1) * 1000.0


def measure_in_hand(problem_file: str, name: str, seed: int) -> dict[str, Any]:
    """One seed's figures (see the module docstring); ``status`` when no plan was found."""
    from nodtamp.evaluate import _make_backend, _make_scene
    from nodtamp.perception import segment_point_clouds
    from nodtamp.perception.in_hand import register_in_hand
    from nodtamp.planning.problem import load_problem
    from nodtamp.solve import solve

    problem = load_problem(problem_file)
    scene = _make_scene(problem, seed)
    backend = _make_backend(problem, seed, scene=scene)
    T_world_obj0 = backend.world.get_pose(name)
    before = np.asarray(segment_point_clouds(backend.observe(), 2000, rng=seed)[name].points, dtype=float)
    sol = solve(problem, seed=seed, backend=backend)
    try:
        if sol.status.value != "SOLVED":
            return {"seed": seed, "status": sol.status.value}
        step = sol.plan.steps[0]
        T_world_ee_grasp = np.asarray(step.adapted.T_world_ee, dtype=float)[-1]
        backend.execute(list(step.commands), check_goal=False, settle_s=0.0)
        obs = backend.observe()
        now = np.asarray(segment_point_clouds(obs, 2000, rng=seed + 1)[name].points, dtype=float)
        fit, corrected = register_in_hand(before, T_world_ee_grasp, obs.T_world_ee, now)
        T_carry = obs.T_world_ee @ np.linalg.inv(T_world_ee_grasp)
        carried = before @ T_carry[:3, :3].T + T_carry[:3, 3]
        # The truth moves the carried cloud to where the object is: T_world_obj_now @ inv(carried object pose).
        T_true = backend.world.get_pose(name) @ np.linalg.inv(T_carry @ T_world_obj0)
        after = np.linalg.norm(
            corrected - (carried @ T_true[:3, :3].T + T_true[:3, 3]), axis=1
        ) * 1000.0
        return {
            "seed": seed,
            "status": "SOLVED",
            "before_max_mm": round(float(_truth_error_mm(carried, T_true).max()), 2),
            "after_max_mm": round(float(after.max()), 2),
            "gain": round(1.0 - fit.chamfer_after_m / fit.chamfer_before_m, 3),
            "believed": fit.believed,
            "fit_shift_max_mm": round(fit.shift_max_m * 1000.0, 2),
        }
    finally:
        sol.close()


def main(argv: list[str] | None = None) -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(prog="python -m nodtamp.bench.in_hand", description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", required=True, help="a problems/*.pddl whose plan starts with a pick")
    ap.add_argument("--object", required=True, help="the object the first skill picks")
    ap.add_argument("--seed", type=int, default=320, help="first development seed")
    ap.add_argument("--trials", type=int, default=8)
    args = ap.parse_args(argv)
    from nodtamp.evaluate import trial_seeds

    rows = [measure_in_hand(args.problem, args.object, s)
            for s in tqdm(trial_seeds(args.trials, "dev", args.seed), desc="in-hand")]
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
