"""Skills benchmark: adaptation of the demo skills, checked against the simulator.

Figures (JSON keys):

* ``rigid_copy.max_mm`` / ``rigid_copy.max_deg``: the demo scene moved rigidly (yaw 40 deg, 14 cm shift):
  largest TCP pose error of the adapted ``mug_handle_pick`` and ``mug_rim_pick`` (and the
  ``mug_cabinet_insert`` after the handle pick when cabinet weights exist) against the demo trajectory
  moved by the same transform (``rigid_copy.skills`` lists which were measured).
* ``handle_pick.end_error_mm`` / ``end_error_deg``: the adapted ``mug_handle_pick`` on each held-out mug
  (MugPicking test scenes, seeds 0..8 = the 9 held-out mugs), final TCP pose against the ground-truth
  handle grasp frame (mean; ``per_trial`` has each); ``handle_pick.lifted`` / ``trials``: executed in
  PyBullet (joint move to the first pose, the adapted set-points, close, lift 15 cm): the mug held
  >= 5 cm above the table (the task's goal).
* ``rim_pick.*``: the same for the adapted ``mug_rim_pick`` against the rim grasp frame.
* ``insert.success`` / ``insert.trials``: MugInsertion test scenes (seeds 0..8), planned and executed by
  ``solve`` with this bench's adaptation settings -- the adapted handle pick and ``mug_cabinet_insert``
  joined by the motion planner, release, retreat -- goal checked. ``insert.planned_error_mm`` /
  ``planned_error_deg`` / ``planned_yaw_error_deg`` (median; ``per_trial`` has each): where the adapted
  plan puts the mug at release -- its true initial pose carried by the adapted insert's last TCP pose
  times the inverse of the adapted grasp -- against the ground-truth stowed pose; the error of the
  adaptation alone, before execution.

Ground truth is read here only to judge (handle frames, success predicates); adaptation sees the
segmented clouds of one observation.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nodtamp.backend import EESetpoints, GripperCommand, JointPath
from nodtamp.bench.metrics import grasp_error
from nodtamp.bench.paths import DEMO_DIR, bench_problem
from nodtamp.errors import UnknownNameError
from nodtamp.geometry import backed_off, interpolate_poses, invert_pose, lifted, make_pose, pose_distance, rot_z
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.plan import Status
from nodtamp.planning.problem import load_problem
from nodtamp.planning.refine import HALF_TURN_Z
from nodtamp.skills import (
    AdaptSettings,
    SkillLibrary,
    adapt_sequence,
    adapt_skill,
    default_model_provider,
    extract_skill,
    read_demo,
    segment_demo,
)
from nodtamp.solve import SolveSettings, solve
from nodtamp.tasks import get_task, make_scene
from nodtamp.tasks.mug_insertion import mug_cabinet_pose
from nodtamp.tasks.task import make_scene_backend

__all__ = ["run_skills_benchmark"]

A_RIGID_YAW, A_RIGID_SHIFT = 0.7, (0.08, -0.12, 0.0)


def _joint_move(backend: Any, T_goal: np.ndarray, duration_s: float = 2.5):
    kin = backend.robot.kinematics
    q0 = backend.controller.q_target.copy()
    res = kin.ik(T_goal, q0, n_random=30, rng=np.random.default_rng(0))
    if not res.success:
        return None
    n = max(2, int(math.ceil(duration_s * backend.controller.control_hz)))
    tau = np.arange(1, n + 1) / n
    s = (10 * tau**3 - 15 * tau**4 + 6 * tau**5)[:, None]
    return JointPath(q0 + (res.q - q0) * s)


def _line(T0: np.ndarray, T1: np.ndarray, duration_s: float, hz: float):
    n = max(2, int(math.ceil(duration_s * hz)))
    return EESetpoints(interpolate_poses(T0, T1, np.arange(1, n + 1) / n))


def _pick_steps(backend: Any, poses: np.ndarray, lift_m: float = 0.15) -> tuple[list[Any] | None, bool]:
    """Joint move to 5 cm behind the first pose (or to the first pose itself where that has no IK, as for a
    hand reaching across the mug), in along the approach, the set-points ``poses`` (K, 4, 4), close, lift;
    the grasp turned half a turn about its approach axis (the same contacts, as ``solve`` tries it) when
    neither pre-pose has an IK. Returns the steps (None when none reaches) and
    whether the grasp was turned (a later skill's TCP poses turn with it)."""
    hz = backend.controller.control_hz
    for turned, back_m in ((False, 0.05), (False, 0.0), (True, 0.05), (True, 0.0)):
        variant = poses @ HALF_TURN_Z if turned else poses
        pre = backed_off(variant[0], back_m)
        move = _joint_move(backend, pre)
        if move is not None:
            poses = variant
            break
    else:
        return None, False
    return [
        move,
        _line(pre, poses[0], 1.0, hz),
        EESetpoints(poses),
        GripperCommand(True, 40.0, 0.8),
        _line(poses[-1], lifted(poses[-1], lift_m), 1.5, hz),
    ], turned


def _rigid_copy(provider: Any, settings: Any) -> dict[str, Any]:
    A = make_pose(rot_z(A_RIGID_YAW), np.array(A_RIGID_SHIFT))
    worst_mm, worst_deg, measured = 0.0, 0.0, {}
    for name in ("mug_handle_cabinet", "mug_rim_bin"):
        demo = read_demo(DEMO_DIR / f"{name}.npz")
        segs = segment_demo(demo)
        try:
            skills = [extract_skill(demo, s, provider) for s in segs]
        except UnknownNameError:  # no weights for the insert/place target: the pick alone
            skills = [extract_skill(demo, segs[0], provider)]
        clouds = {
            n: PointCloud(n, c.category, c.points @ A[:3, :3].T + A[:3, 3]) for n, c in demo.clouds.items()
        }
        for a, s in zip(
            adapt_sequence([(s, None) for s in skills], clouds, model_provider=provider, settings=settings),
            skills,
            strict=True,
        ):
            dt, dr = pose_distance(a.T_world_ee, A @ s.traj)
            mm, deg = float(dt.max() * 1000), float(np.degrees(dr.max()))
            measured[s.label] = {"max_mm": mm, "max_deg": deg, "seconds": a.seconds}
            worst_mm, worst_deg = max(worst_mm, mm), max(worst_deg, deg)
    return {"max_mm": worst_mm, "max_deg": worst_deg, "skills": measured}


def _truth_loss(provider: Any, skill: Any, cloud: np.ndarray, T_world_ee: np.ndarray) -> float:
    """||z_key - psi(T_world_ee | cloud)||: the skill's key-pose descriptor distance at a TCP pose (4, 4)."""
    from nodtamp.ndf import descriptor

    z = descriptor(provider(skill.feature_category), cloud, np.asarray(T_world_ee)[None], skill.query_points)
    return float(np.linalg.norm(np.asarray(z).reshape(-1) - np.asarray(skill.features[-1]).reshape(-1)))


def demo_pick(provider: Any, grasp: str = "handle") -> Any:
    """The pick skill of the tabletop demo that grasps the mug by its ``grasp`` ("handle" or "rim")."""
    demo = read_demo(DEMO_DIR / ("mug_rim_bin.npz" if grasp == "rim" else "mug_handle_cabinet.npz"))
    return extract_skill(demo, segment_demo(demo)[0], provider)


@contextlib.contextmanager
def perceived_mug_scene(seed: int, grasp: str = "handle") -> Iterator[tuple[Any, dict, Any, np.ndarray]]:
    """The MugPicking test scene ``seed``: its backend, the perceived clouds (2000 points), the mug's
    instance and its true ``grasp`` frame T_world_grasp (4, 4) -- ground truth, to score only."""
    task = get_task("MugPicking")
    scene = task.make_scene(seed, split="test")
    with task.make_backend(scene) as b:
        clouds = segment_point_clouds(b.observe(), 2000, rng=seed)
        mug = scene.object("mug").instance
        yield b, clouds, mug, b.world.get_pose("mug") @ mug.frame(f"{grasp}_grasp")


def _pick(provider: Any, settings: Any, seeds: range, grasp: str = "handle") -> dict[str, Any]:
    pick = demo_pick(provider, grasp)
    trials = []
    for seed in seeds:
        with perceived_mug_scene(seed, grasp) as (b, clouds, mug, G):
            a = adapt_skill(pick, clouds, model_provider=provider, settings=settings)
            mm, deg = grasp_error(a.T_world_grasp, G)  # angle up to the gripper's half-turn symmetry
            steps, _ = _pick_steps(b, a.T_world_ee)
            out = b.execute(steps) if steps is not None else None
            trials.append(
                {
                    "seed": seed,
                    "mug": mug.name,
                    "end_error_mm": mm,
                    "end_error_deg": deg,
                    "lifted": bool(out is not None and out.success),
                    "messages": list(out.messages) if out is not None else ["grasp approach unreachable"],
                    "adapt_seconds": a.seconds,
                    "loss": float(a.losses[-1]),
                    # The descriptor distance of the true grasp (scoring only): a found grasp that scores
                    # lower is the field's error, one that scores higher the search's.
                    "truth_loss": _truth_loss(provider, pick, np.array(clouds["mug"].points, dtype=float), G),
                    # Which candidate of the grasp check won, and both mismatches (metres).
                    "grasp": "registration" if "grasp_registration" in a.meta else "field",
                    "grasp_mismatch_m": a.meta.get("grasp_mismatch_m"),
                }
            )
        t = trials[-1]
        print(
            f"{grasp} pick seed {seed} ({t['mug']}): {t['end_error_mm']:.1f} mm {t['end_error_deg']:.1f} deg "
            f"lifted={t['lifted']}"
        )
    return {
        "end_error_mm": float(np.mean([t["end_error_mm"] for t in trials])),
        "end_error_deg": float(np.mean([t["end_error_deg"] for t in trials])),
        "lifted": sum(t["lifted"] for t in trials),
        "trials": len(trials),
        "per_trial": trials,
    }


def _insert(provider: Any, settings: Any, seeds: range) -> dict[str, Any]:
    problem = load_problem(bench_problem("MugInsertion"))
    library = SkillLibrary.from_domain(problem.domain_dir, model_provider=provider)
    ok, per = 0, []
    for seed in seeds:
        scene = make_scene(problem, seed)
        # The adapted skills are joined and executed as solve does (motion planned to a pre-pose along the
        # demo's direction, the held object in the planning scene): the bench's earlier open-loop joint
        # moves carried the mug into the cabinet's front on 7 of 9 seeds, which says nothing of the
        # adaptation.
        sol = solve(
            problem, seed=seed, settings=SolveSettings(adapt=settings), library=library,
            model_provider=provider, backend=make_scene_backend(scene),
        )
        try:
            inst = {o.name: o.instance for o in scene.objects}
            rec: dict[str, Any] = {"seed": seed, "mug": inst["mug"].name}
            if sol.status is Status.SOLVED:
                a_pick, a_ins = (s.adapted for s in sol.plan.steps)
                # The TCP at the grasp and at the release as commanded: solve may have turned the grasp half a
                # turn about its approach axis, and the adapted pick's poses are then not the executed ones.
                T_grasp, T_release = (s.commands[2].T_world_ee[-1] for s in sol.plan.steps)
                # Ground truth, to judge only: where the plan puts the mug at release, against the stowed pose.
                world = sol.backend.world
                T_goal = mug_cabinet_pose(inst["mug"], inst["cabinet"], world.get_pose("cabinet"))
                T_planned = T_release @ invert_pose(T_grasp) @ world.get_pose("mug")
                err_m, err_rad = (float(x) for x in pose_distance(T_planned, T_goal))
                R_rel = T_goal[:3, :3].T @ T_planned[:3, :3]
                rec.update(
                    planned_error_mm=round(err_m * 1000, 1), planned_error_deg=round(math.degrees(err_rad), 1),
                    planned_yaw_error_deg=round(math.degrees(math.atan2(R_rel[1, 0], R_rel[0, 0])), 1),
                    adapt_seconds=round(a_pick.seconds + a_ins.seconds, 2),
                )
                out = sol.execute()
                success, msg = bool(out.success), "; ".join(out.messages)
            else:
                success, msg = False, f"{sol.status.value}: {sol.messages[-1] if sol.messages else ''}"
        finally:
            sol.close()
        ok += success
        rec.update(success=success, message=msg)
        per.append(rec)
        print(f"insert seed {seed} ({rec['mug']}): success={success} planned error "
              f"{rec.get('planned_error_mm')} mm / {rec.get('planned_error_deg')} deg {msg}")
    med = {
        k: float(np.median([abs(p[k]) for p in per if k in p])) if any(k in p for p in per) else None
        for k in ("planned_error_mm", "planned_error_deg", "planned_yaw_error_deg")
    }
    return {"success": ok, "trials": len(per), **med, "per_trial": per}


SECTIONS = ("rigid_copy", "handle_pick", "rim_pick", "insert")


def run_skills_benchmark(
    json_path: str | os.PathLike[str] | None = None,
    *,
    model_provider: Any = None,
    pick_seeds: int = 9,
    insert_seeds: int = 9,
    settings: Any = None,
    sections: list[str] | None = None,
) -> dict[str, Any]:
    """Measure the figures above; writes them to ``json_path`` (if given) as they come and returns them.

    Sections whose NDF weights are missing are recorded as ``{"skipped": reason}``. ``sections``:
    run only these (of ``SECTIONS``) and keep the other sections already in ``json_path``, e.g. to
    remeasure what new weights of one category change.
    """
    torch.set_num_threads(1)
    provider = model_provider or default_model_provider
    settings = settings or AdaptSettings()
    unknown = sorted(set(sections or ()) - set(SECTIONS))
    if unknown:
        raise UnknownNameError("skills bench section", unknown[0], SECTIONS)
    results: dict[str, Any] = {}
    if sections is not None and json_path is not None and Path(json_path).exists():
        results = json.loads(Path(json_path).read_text())

    def save() -> None:
        if json_path is not None:
            Path(json_path).write_text(json.dumps(results, indent=1) + "\n")

    runs = (
        ("rigid_copy", lambda: _rigid_copy(provider, settings)),
        ("handle_pick", lambda: _pick(provider, settings, range(pick_seeds), "handle")),
        ("rim_pick", lambda: _pick(provider, settings, range(pick_seeds), "rim")),
        ("insert", lambda: _insert(provider, settings, range(insert_seeds))),
    )
    for key, fn in runs:
        if sections is not None and key not in sections:
            continue
        t0 = time.perf_counter()
        try:
            results[key] = fn()
        except UnknownNameError as e:
            results[key] = {"skipped": str(e)}
        results[key]["seconds"] = time.perf_counter() - t0
        print(key, {k: v for k, v in results[key].items() if k not in ("per_trial", "skills")})
        save()
    return results


def main(argv: list[str] | None = None) -> None:
    """``python -m nodtamp.bench.skills [out.json] [--pick-seeds N] [--insert-seeds N] [--sections A,B]``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_path", nargs="?", default=None)
    ap.add_argument("--pick-seeds", type=int, default=9)
    ap.add_argument("--insert-seeds", type=int, default=9)
    ap.add_argument("--sections", default=None,
                    help=f"comma-separated subset of {','.join(SECTIONS)}; the others stay as in out.json")
    a = ap.parse_args(argv)
    run_skills_benchmark(a.json_path, pick_seeds=a.pick_seeds, insert_seeds=a.insert_seeds,
                         sections=a.sections.split(",") if a.sections else None)


if __name__ == "__main__":
    main()
