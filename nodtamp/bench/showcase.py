"""``make demo`` / ``nodtamp demo``: the most complete pipeline that exists so far, with pictures.

1. Builds every procedural object family, exports the demo instances (OBJ + cached VHACD
   collision decomposition) and draws a gallery of the demo mug beside the held-out mugs.
2. With trained NDF weights: transfers the demo mug's handle grasp to each held-out mug from its
   point cloud alone (random pose), draws the result and prints the errors against ground truth.
3. TableClearHard end to end: ``nodtamp.solve`` on this checkout's ``problems/table_clear_hard.pddl``
   (perception, skeleton, reasoning, adaptation, motion), executed in PyBullet, with a GIF of the execution and the
   solution's JSON (status, skeleton, chosen demos, timings, success).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from nodtamp.bench.metrics import grasp_error, surface_cloud
from nodtamp.bench.paths import bench_problem
from nodtamp.geometry import random_pose
from nodtamp.ndf import available_categories, descriptor, gripper_query_points, load_model, ndf_optimize
from nodtamp.plan import Status
from nodtamp.shapes import FAMILIES, get_family
from nodtamp.solve import solve
from nodtamp.tasks import make_backend


def _draw_mesh(ax, mesh, color: str = "#7fa7d6") -> None:
    v, f = mesh.vertices, mesh.faces
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color=color, linewidth=0, alpha=0.9, shade=True)
    lo, hi = mesh.bounds
    c, r = (lo + hi) / 2, float(np.max(hi - lo)) / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_axis_off()


def draw_gallery(path: Path) -> Path:
    """PNG: demo mug, the 9 held-out mugs, and the demo instance of every other family."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mugs = FAMILIES["mug"]
    items = [("demo mug", mugs.demo_instance(), "#d68f5c")]
    items += [(f"held-out {i + 1}", m, "#7fa7d6") for i, m in enumerate(mugs.test_instances())]
    items += [(name, fam.demo_instance(), "#8fbf7f") for name, fam in FAMILIES.items() if name != "mug"]
    cols = 6
    rows = int(np.ceil(len(items) / cols))
    fig = plt.figure(figsize=(3 * cols, 3 * rows))
    for i, (label, inst, color) in enumerate(items):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        _draw_mesh(ax, inst.mesh(), color)
        h = inst.mesh().bounds[1][2] * 100
        ax.set_title(f"{label}\n{h:.1f} cm tall", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def grasp_transfer_demo(out: Path, seed: int = 0) -> dict:
    """Transfer the demo handle grasp to every held-out mug; PNG of clouds + grasp frames, JSON errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(seed)
    model = load_model("mug")
    fam = get_family("mug")
    demo = fam.demo_instance()
    qp = gripper_query_points()
    P_demo = surface_cloud(demo, np.eye(4), 1024, rng)
    z = descriptor(model, P_demo, demo.frame("handle_grasp"), qp)
    results = []
    fig = plt.figure(figsize=(15, 9))
    for i, mug in enumerate(fam.test_instances()):
        T_world_mug = random_pose(rng, 0.2)
        P = surface_cloud(mug, T_world_mug, 1024, rng)
        res = ndf_optimize(model, P, z, qp, n_starts=16, iters=300, rng=rng)
        T_gt = T_world_mug @ mug.frame("handle_grasp")
        mm, deg = grasp_error(res.best_pose, T_gt)
        results.append({"mug": mug.name, "error_mm": round(mm, 2), "error_deg": round(deg, 2)})
        print(f"  {mug.name:<16} handle grasp transferred: {mm:5.1f} mm, {deg:5.1f} deg from ground truth")
        ax = fig.add_subplot(3, 3, i + 1, projection="3d")
        ax.scatter(*P.T, s=1, c="#7fa7d6")
        gripper = res.best_pose[:3, :3] @ qp.T + res.best_pose[:3, 3:4]
        ax.scatter(*gripper, s=2, c="#d62728")
        for k, col in enumerate(("r", "g", "b")):
            for T, style in ((res.best_pose, "-"), (T_gt, ":")):
                a = T[:3, 3]
                b = a + 0.04 * T[:3, k]
                ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], col + style, linewidth=2)
        c = P.mean(0)
        for setter, j in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
            setter(c[j] - 0.08, c[j] + 0.08)
        ax.set_title(f"{mug.name}: {mm:.1f} mm / {deg:.1f} deg", fontsize=9)
        ax.set_axis_off()
    fig.suptitle("Demo handle grasp transferred by ndf-optimize (solid: result, dotted: ground truth)")
    fig.tight_layout()
    fig.savefig(out / "handle_grasp_transfer.png", dpi=80)
    plt.close(fig)
    summary = {"trials": results, "median_mm": float(np.median([r["error_mm"] for r in results]))}
    (out / "handle_grasp_transfer.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run_demo(out: Path) -> None:
    out = Path(out)
    (out / "meshes").mkdir(parents=True, exist_ok=True)
    print("[1/3] procedural objects: exporting demo instances with VHACD collision meshes")
    for name, fam in FAMILIES.items():
        inst = fam.demo_instance()
        visual = inst.export_obj(out / "meshes")
        collision = inst.collision_obj()
        print(f"  {name:<8} watertight={inst.mesh().is_watertight}  {visual.name}  collision: {collision}")
    print(f"  gallery: {draw_gallery(out / 'shapes.png')}")
    if "mug" not in available_categories():
        print("[2/3] no trained mug NDF shipped; run `nodtamp train-ndf --category mug` first")
        return
    print("[2/3] NDF grasp transfer: demo mug -> 9 held-out mugs (point clouds only)")
    summary = grasp_transfer_demo(out)
    print(f"  median error {summary['median_mm']:.1f} mm; picture: {out / 'handle_grasp_transfer.png'}")
    print(f"[3/3] TableClearHard end to end (seed {DEMO_SEED}): solve, execute, GIF")
    table_clear_hard_demo(out, DEMO_SEED)


# The layout `make demo` plans: one that `ours` solves and executes with the shipped weights, so the
# GIF shows the whole task (on some layouts a handle grasp lands off and the mug swings out of the hand).
DEMO_SEED = 3


def table_clear_hard_demo(out: Path, seed: int = DEMO_SEED) -> dict:
    """Solve and execute TableClearHard; writes table_clear_hard.gif and table_clear_hard.json."""
    torch.set_num_threads(1)
    sol = solve(bench_problem("TableClearHard"), seed=seed, backend_factory=make_backend)
    print(f"  status {sol.status.value}; skeleton: {', '.join(sol.skeleton)}")
    print(f"  chosen demos: {', '.join(sol.chosen_demos)}")
    print("  planning timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in sol.timings.items()))
    for m in sol.messages:
        print(f"    {m}")
    outcome = None
    try:
        if sol.status is Status.SOLVED:
            outcome = sol.execute(gif=out / "table_clear_hard.gif")
            print(f"  executed: success={outcome.success} ({'; '.join(outcome.messages)}); "
                  f"animation: {out / 'table_clear_hard.gif'}")
    finally:
        sol.close()
    d = sol.to_dict(outcome)
    (out / "table_clear_hard.json").write_text(json.dumps(d, indent=1) + "\n")
    return d
