"""ToolHang adaptation benchmark: where the adapted frame insertion and tool hang put their objects,
against the ground truth, with and without the target-side steps of local refinement.

Figures (JSON keys, one entry per seed in ``per_seed``; ``median`` of the absolute values):

* ``insert.arm_heading_deg`` / ``insert.arm_heading_deg_no_heading``: the frame's hook-arm heading at
  release as the adapted plan puts it (the frame's true initial pose carried by the insertion's last TCP
  pose times the inverse of the adapted grasp) minus that of ``frame_stand_pose`` (the demo's relation,
  arm along the stand's +x), degrees, with ``Corrections.target_heading`` on / off.
* ``insert.tip_error_mm``: the planned peg tip against the ground-truth one (target heading on).
* ``hang.key_error_mm`` / ``key_error_deg`` (and ``*_no_fallback``): the adapted ``tool_hang`` key pose
  (the tool's query frame at release) in the frame's hook frame against the demo's, on the frame's
  observed cloud moved by the ground-truth insertion (what a plan believes after a perfect insertion),
  with the registration fallbacks on / off (``Corrections.grasp_check``, ``held_registration`` and
  ``target_registration`` together); ``hang.field_loss``: the field's descriptor distance at that key pose.

``paper_answers`` gives the same two answers by the paper's method alone (every correction off, the full
SE(3) search at solve's budget): the planned peg tip's distance from the true one, along and across the
hole's axis, and the hang's key pose against the demo's relation. Both take the skills' contact region
(``SkillConfig.contact_radius``) as an argument. ``python -m nodtamp.bench.toolhang [--paper]
[--contact-radius M] [--seeds N]`` prints either.

Ground truth is read here only to judge; adaptation sees the segmented clouds of one observation.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from nodtamp.bench.paths import DEMO_DIR, bench_problem
from nodtamp.geometry import invert_pose
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.planning.problem import load_problem
from nodtamp.shapes import demo_toolhang
from nodtamp.skills import AdaptSettings, Corrections, SkillLibrary
from nodtamp.skills.adaptation import adapt_sequence
from nodtamp.skills.skill import SkillConfig
from nodtamp.solve import FAST_ADAPT, SolveSettings
from nodtamp.tasks import make_backend, make_scene
from nodtamp.tasks.tool_hang import frame_stand_pose

__all__ = ["paper_answers", "run_toolhang_benchmark"]


def _yaw_deg(R: np.ndarray) -> float:
    return math.degrees(math.atan2(R[1, 0], R[0, 0]))


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(c, -1.0, 1.0))))


def _fallback(on: bool) -> dict[str, bool]:
    """The registration fallbacks (``Corrections`` flags) on or off together: the grasp check of the picks,
    and the registration of the held object and of the target where the field failed on them."""
    return {"grasp_check": on, "held_registration": on, "target_registration": on}


def _demo_hang_relation(hang: Any) -> np.ndarray:
    """``T_hook_query``: the hang skill's key query pose in the demo frame's hook frame, at the release."""
    _, frame, _ = demo_toolhang()
    rec = np.load(DEMO_DIR / "tool_hang.npz")
    closed = rec["gripper_closed"].astype(int)
    release = int(np.where(np.diff(closed) < 0)[0][-1])  # the last opening of the gripper
    T_world_frame = rec["T_world_obj"][release, 1]  # objects in the demo: stand, frame, tool
    return invert_pose(T_world_frame @ frame.frame("hook")) @ hang.T_world_query[-1]


def _hang_error(skill: dict[str, Any], clouds: dict[str, Any], settings: Any, T_f0: np.ndarray, T_gt: np.ndarray,
                hook: np.ndarray) -> tuple[float, float, float]:
    """The tool pick and hang adapted on the frame's observed cloud carried from its observed pose ``T_f0``
    into its true place in the stand ``T_gt`` (what a plan believes after a perfect insertion): the hang's
    key pose in the hook frame (``hook``, in the frame's own) against the demo's, mm and deg, and the
    field's descriptor distance there."""
    M = T_gt @ invert_pose(T_f0)
    c = clouds["frame"]
    moved = dict(clouds)
    moved["frame"] = PointCloud(c.name, c.category, (np.asarray(c.points) @ M[:3, :3].T + M[:3, 3]).astype(np.float32))
    _, hang = adapt_sequence([(skill["tool_pick"], None), (skill["tool_hang"], None)], moved, settings=settings)
    got = invert_pose(T_gt @ hook) @ hang.T_world_query[-1]
    want = _demo_hang_relation(skill["tool_hang"])
    return 1000 * float(np.linalg.norm(got[:3, 3] - want[:3, 3])), _angle_deg(got, want), float(hang.losses[-1])


def _seed_figures(problem: Any, library: Any, seed: int, settings: Any) -> dict[str, float]:
    skill = {s.label: s for s in library.skills}
    backend = make_backend(problem, seed)
    try:
        clouds = segment_point_clouds(backend.observe(), SolveSettings().n_points, rng=np.random.default_rng(seed))
        scene = make_scene(problem, seed)
        frame, stand = scene.object("frame"), scene.object("stand")
        T_f0, T_s = backend.world.get_pose("frame"), backend.world.get_pose("stand")
        T_gt = frame_stand_pose(frame.instance, stand.instance, T_s)
        hook = frame.instance.frame("hook")
        out: dict[str, float] = {}
        for on in (True, False):
            s = dataclasses.replace(settings, corrections=dataclasses.replace(settings.corrections, target_heading=on))
            pick, ins = adapt_sequence([(skill["frame_pick"], None), (skill["frame_stand_insert"], None)], clouds,
                                       settings=s)
            T_plan = ins.T_world_ee[-1] @ invert_pose(pick.T_world_ee[-1]) @ T_f0
            d = _yaw_deg((T_plan @ hook)[:3, :3]) - _yaw_deg((T_gt @ hook)[:3, :3])
            out["arm_heading_deg" if on else "arm_heading_deg_no_heading"] = (d + 180.0) % 360.0 - 180.0
            if on:
                tip = frame.instance.frame("peg_tip")
                out["tip_error_mm"] = 1000 * float(np.linalg.norm((T_plan @ tip)[:3, 3] - (T_gt @ tip)[:3, 3]))
        for on in (True, False):
            s = dataclasses.replace(settings, corrections=dataclasses.replace(settings.corrections, **_fallback(on)))
            mm, deg, loss = _hang_error(skill, clouds, s, T_f0, T_gt, hook)
            tag = "" if on else "_no_fallback"
            out["key_error_mm" + tag], out["key_error_deg" + tag] = mm, deg
            if not on:
                out["field_loss"] = loss
        return out
    finally:
        backend.close()


def _library(problem: Any, contact_radius: float | None) -> Any:
    """The domain's skills; with another contact region than the default, extracted afresh."""
    if contact_radius == SkillConfig().contact_radius:
        return SkillLibrary.from_domain(problem.domain_dir)
    return SkillLibrary.from_domain(problem.domain_dir, config=SkillConfig(contact_radius=contact_radius))


def paper_answers(seeds: int = 6, contact_radius: float | None = SkillConfig().contact_radius) -> dict[str, Any]:
    """The paper's method alone on ToolHang test scenes ``0..seeds-1`` (module docstring): per seed the
    planned peg tip's error (``tip_mm``, across the hole's axis ``tip_radial_mm``) and the hang's key pose
    against the demo's relation (``hang_mm``, ``hang_deg``), and their medians."""
    problem = load_problem(bench_problem("ToolHang"))
    skill = {s.label: s for s in _library(problem, contact_radius).skills}
    rows = []
    for seed in tqdm(range(int(seeds)), desc="toolhang, paper's method"):
        s = AdaptSettings(n_starts=FAST_ADAPT.n_starts_se3 or FAST_ADAPT.n_starts,
                          iters=FAST_ADAPT.iters_se3 or FAST_ADAPT.iters, refine_iters=FAST_ADAPT.refine_iters,
                          seed=seed, corrections=Corrections.off())
        backend = make_backend(problem, seed)
        try:
            clouds = segment_point_clouds(backend.observe(), SolveSettings().n_points, rng=np.random.default_rng(seed))
            scene = make_scene(problem, seed)
            frame, stand = scene.object("frame"), scene.object("stand")
            T_f0 = backend.world.get_pose("frame")
            T_gt = frame_stand_pose(frame.instance, stand.instance, backend.world.get_pose("stand"))
            pick, ins = adapt_sequence([(skill["frame_pick"], None), (skill["frame_stand_insert"], None)], clouds,
                                       settings=s)
            T_plan = ins.T_world_ee[-1] @ invert_pose(pick.T_world_ee[-1]) @ T_f0
            tip = frame.instance.frame("peg_tip")
            d = (T_plan @ tip)[:3, 3] - (T_gt @ tip)[:3, 3]
            axis = T_gt[:3, 2]
            hang_mm, hang_deg, _ = _hang_error(skill, clouds, s, T_f0, T_gt, frame.instance.frame("hook"))
            rows.append({"seed": seed, "tip_mm": 1000 * float(np.linalg.norm(d)),
                         "tip_radial_mm": 1000 * float(np.linalg.norm(d - axis * (d @ axis))),
                         "hang_mm": hang_mm, "hang_deg": hang_deg})
        finally:
            backend.close()
    keys = ("tip_mm", "tip_radial_mm", "hang_mm", "hang_deg")
    return {"contact_radius": contact_radius, "median": {k: statistics.median(r[k] for r in rows) for k in keys},
            "per_seed": rows}


def run_toolhang_benchmark(seeds: int = 6, json_path: str | Path | None = None,
                           contact_radius: float | None = SkillConfig().contact_radius) -> dict[str, Any]:
    """Figures of the module docstring on ToolHang test scenes ``0..seeds-1``; prints them and writes
    ``json_path`` when given (after every seed, so an interrupted run keeps what it measured)."""
    problem = load_problem(bench_problem("ToolHang"))
    library = _library(problem, contact_radius)
    per_seed: list[dict[str, float]] = []
    insert_keys = ("arm_heading_deg", "arm_heading_deg_no_heading", "tip_error_mm")
    hang_keys = ("key_error_mm", "key_error_deg", "key_error_mm_no_fallback", "key_error_deg_no_fallback",
                 "field_loss")
    result: dict[str, Any] = {}
    for seed in tqdm(range(int(seeds)), desc="toolhang bench"):
        settings = AdaptSettings(n_starts=FAST_ADAPT.n_starts, iters=FAST_ADAPT.iters,
                                 refine_iters=FAST_ADAPT.refine_iters, seed=seed)
        per_seed.append({"seed": seed, **_seed_figures(problem, library, seed, settings)})
        result = {
            "insert": {k: statistics.median(abs(r[k]) for r in per_seed) for k in insert_keys},
            "hang": {k: statistics.median(abs(r[k]) for r in per_seed) for k in hang_keys},
            "per_seed": per_seed,
        }
        if json_path is not None:
            Path(json_path).write_text(json.dumps(result, indent=2))
    for r in per_seed:
        print(
            f"seed {r['seed']}: arm heading {r['arm_heading_deg']:+.1f} deg "
            f"(without the target heading {r['arm_heading_deg_no_heading']:+.1f}), tip {r['tip_error_mm']:.1f} mm; "
            f"hang key {r['key_error_mm']:.1f} mm / {r['key_error_deg']:.1f} deg (without the fallback "
            f"{r['key_error_mm_no_fallback']:.1f} mm / {r['key_error_deg_no_fallback']:.1f} deg, field distance "
            f"{r['field_loss']:.2f})"
        )
    print("medians:", json.dumps({k: result[k] for k in ("insert", "hang")}))
    return result


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m nodtamp.bench.toolhang", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="ToolHang test scenes 0..N-1")
    ap.add_argument("--contact-radius", type=float, default=SkillConfig().contact_radius, metavar="M",
                    help="the skills' contact region, metres (SkillConfig.contact_radius)")
    ap.add_argument("--paper", action="store_true", help="the paper's method alone (paper_answers)")
    args = ap.parse_args(argv)
    if args.paper:
        print(json.dumps(paper_answers(args.seeds, args.contact_radius), indent=1))
    else:
        run_toolhang_benchmark(args.seeds, contact_radius=args.contact_radius)


if __name__ == "__main__":
    main()
