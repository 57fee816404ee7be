"""``nodtamp bench sim``: replay success of every demo, perception accuracy, IK accuracy and step times.

Figures (JSON keys):

* ``replay.<demo>.success`` / ``replay.<demo>.trials``: open-loop replays of each shipped demo on its own
  recorded layout that reached the demo's goal; trial ``i`` perturbs the dynamic objects' initial poses
  (seed ``i``; seed 0 unperturbed, see ``nodtamp.tasks.demonstrator.replay_demo``).
* ``perception_chamfer_mm``: mean symmetric Chamfer distance (mm) between fused noise-free clouds (2000
  points, 4 cameras) and mesh-surface samples of the demo mug and three held-out mugs.
* ``ik_error_mm``: largest TCP position error (mm) of multi-start IK over random reachable poses (FK of
  random joint configurations); ``ik_rotation_error_deg`` the largest rotation error.
* ``timing``: seconds per physics step, per control step (replays), per ``observe`` (4 renders) and per IK.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

from nodtamp.bench.paths import DEMO_DIR
from nodtamp.geometry import make_pose, pose_distance, rot_z, transform_points
from nodtamp.perception import chamfer_distance, segment_point_clouds
from nodtamp.shapes import get_family
from nodtamp.sim import PyBulletBackend
from nodtamp.sim.kinematics import HOME_JOINTS, PandaKinematics
from nodtamp.skills.demo import load_demo, save_demo
from nodtamp.tasks import get_task
from nodtamp.tasks.demonstrator import DEMOS, record_demo, replay_demo

__all__ = ["run_sim_benchmark"]


def _perception_chamfer_mm(n_mugs: int = 4) -> float:
    fam = get_family("mug")
    mugs = [fam.demo_instance(), *fam.test_instances()[: n_mugs - 1]]
    out = []
    for i, mug in enumerate(mugs):
        with PyBulletBackend() as b:
            b.world.add_object(mug, make_pose(rot_z(0.7 + 0.9 * i), [0.5, -0.05 + 0.03 * i, 0.0]), name="mug")
            b.world.settle()
            cloud = segment_point_clouds(b.observe(), 2000)["mug"]
            surface, _ = trimesh.sample.sample_surface(mug.mesh(), 40000, seed=0)
            out.append(chamfer_distance(cloud.points, transform_points(b.world.get_pose("mug"), surface)))
    return float(np.mean(out) * 1000)


def _ik_errors(n: int = 50) -> tuple[float, float, float]:
    kin = PandaKinematics()
    rng = np.random.default_rng(0)
    dps, drs, t = [], [], 0.0
    for _ in range(n):
        T = kin.fk(rng.uniform(kin.lower, kin.upper))
        t0 = time.perf_counter()
        res = kin.ik(T, HOME_JOINTS, rng=rng)
        t += time.perf_counter() - t0
        dp, dr = pose_distance(kin.fk(res.q), T)
        dps.append(float(dp))
        drs.append(float(dr))
    return max(dps) * 1000, float(np.degrees(max(drs))), t / n


def _physics_step_s(n: int = 480) -> float:
    task = get_task("MugInsertion")
    with task.make_backend(task.make_scene(0, split="demo")) as b:
        t0 = time.perf_counter()
        b.world.step(n)
        return (time.perf_counter() - t0) / n


def run_sim_benchmark(
    json_path: str | os.PathLike[str] | None = None,
    seeds: int = 20,
    demo_dir: str | os.PathLike[str] = DEMO_DIR,
    demos: list[str] | None = None,
) -> dict[str, Any]:
    """Replay every demo in ``demo_dir`` over ``seeds`` seeds and measure perception, IK and timings.

    Prints a table; writes the figures to ``json_path`` (if given) and returns them. Demos missing from
    ``demo_dir`` are recorded first (seed 0) and saved there.
    """
    results: dict[str, Any] = {"replay": {}, "timing": {}}
    control_steps, control_time = 0, 0.0
    for name in demos or list(DEMOS):
        path = Path(demo_dir) / f"{name}.npz"
        if not path.exists():
            print(f"{path} missing: recording it (seed 0)")
            save_demo(record_demo(name, 0), demo_dir)
        demo = load_demo(path)
        ok, failures = 0, []
        t0 = time.perf_counter()
        for seed in tqdm(range(seeds), desc=f"replay {name}", leave=False):
            out = replay_demo(demo, seed)
            ok += bool(out.success)
            if not out.success:
                failures.append(seed)
        dt = time.perf_counter() - t0
        n_ctrl = seeds * len(demo.steps)
        control_steps += n_ctrl
        control_time += dt
        results["replay"][name] = {
            "success": ok,
            "trials": seeds,
            "failed_seeds": failures,
            "seconds_per_replay": dt / seeds,
        }
        print(f"replay {name:20s} {ok:2d}/{seeds}  ({dt / seeds:.1f} s per replay)")
    results["perception_chamfer_mm"] = _perception_chamfer_mm()
    print(f"perception Chamfer (no noise, 4 mugs): {results['perception_chamfer_mm']:.2f} mm")
    ik_mm, ik_deg, ik_s = _ik_errors()
    results["ik_error_mm"], results["ik_rotation_error_deg"] = ik_mm, ik_deg
    print(
        f"IK worst error over 50 random poses: {ik_mm:.3f} mm / {ik_deg:.3f} deg ({ik_s * 1000:.0f} ms each)"
    )
    with PyBulletBackend() as b:
        t0 = time.perf_counter()
        for _ in range(3):
            b.observe()
        results["timing"]["observe_s"] = (time.perf_counter() - t0) / 3
    results["timing"]["ik_s"] = ik_s
    results["timing"]["physics_step_s"] = _physics_step_s()
    results["timing"]["control_step_s"] = control_time / max(control_steps, 1)
    for k, v in results["timing"].items():
        print(f"timing {k:16s} {v * 1000:8.2f} ms")
    if json_path is not None:
        Path(json_path).write_text(json.dumps(results, indent=1) + "\n")
    return results
