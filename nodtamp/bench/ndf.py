"""``nodtamp bench ndf``: occupancy IoU, invariance, grasp/placement transfer and adaptation speed.

Every figure is measured on the shipped weights against ground-truth semantic frames of the
procedural shapes (ground truth is used here only to score; the optimiser sees clouds alone).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from nodtamp.bench.metrics import axis_tilt_deg, grasp_error, surface_cloud
from nodtamp.bench.ndf_diagnostics import run_diagnostics
from nodtamp.bench.ndf_table import format_table
from nodtamp.geometry import invert_pose, make_pose, pose_distance, random_pose, random_rotation
from nodtamp.ndf.descriptor import (
    DescriptorField,
    centroid_frame,
    contact_region_points,
    descriptor,
    gripper_query_points,
    object_query_points,
)
from nodtamp.ndf.inspect import occupancy_iou_report
from nodtamp.ndf.optimize import ndf_optimize
from nodtamp.ndf.trajectory import adapt_trajectory, clear_localize_cache
from nodtamp.ndf.weights import available_categories, load_model
from nodtamp.shapes import get_family
from nodtamp.shapes.cabinet import Cabinet
from nodtamp.shapes.toolhang import demo_toolhang, toolhang_set


def _tz(d: float) -> np.ndarray:
    return make_pose(t=np.array([0.0, 0.0, d]))


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return make_pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))


def _summary(errors: list[tuple[float, float]], free_axis_tilts: list[float] | None = None) -> dict:
    """Median / worst position (mm) and angle (deg) errors. ``free_axis_tilts``: the errors' angles taken
    modulo rotation about a body axis the target leaves free (the tilt of that axis); the full angles
    are then kept as ``*_full_deg``."""
    mm = np.array([e[0] for e in errors])
    deg = np.array([e[1] for e in errors])
    extra = {}
    if free_axis_tilts is not None:
        extra = {"median_full_deg": float(np.median(deg)), "max_full_deg": float(deg.max()),
                 "per_trial_full_deg": [round(float(x), 2) for x in deg]}
        deg = np.asarray(free_axis_tilts, dtype=float)
    return {
        "median_mm": float(np.median(mm)),
        "max_mm": float(mm.max()),
        "median_deg": float(np.median(deg)),
        "max_deg": float(deg.max()),
        "per_trial_mm": [round(float(x), 2) for x in mm],
        "per_trial_deg": [round(float(x), 2) for x in deg],
    } | extra


def invariance_error(model, rng: np.random.Generator, trials: int = 10) -> float:
    """Max over random SE(3) moves g of ||psi(gT | gP) - psi(T | P)|| / ||psi(T | P)||."""
    mug = get_family("mug").demo_instance()
    qp = gripper_query_points()
    worst = 0.0
    for _ in range(trials):
        P = surface_cloud(mug, np.eye(4), 1024, rng)
        T = make_pose(random_rotation(rng), P.mean(0) + rng.normal(scale=0.03, size=3))
        g = random_pose(rng, translation_scale=0.5)
        z0 = descriptor(model, P, T, qp)
        z1 = descriptor(model, P @ g[:3, :3].T + g[:3, 3], g @ T, qp)
        worst = max(worst, float(np.linalg.norm(z1 - z0) / np.linalg.norm(z0)))
    return worst


def grasp_transfer(model, frame_name: str, rng: np.random.Generator, n_starts: int, iters: int,
                   progress: bool = True, instances: list | None = None) -> dict:
    """Transfer a grasp frame of the demo mug to each held-out mug (or each of ``instances``) in a random
    pose."""
    fam = get_family("mug")
    demo = fam.demo_instance()
    qp = gripper_query_points()
    T_world_demo = random_pose(rng, 0.3)
    P_demo = surface_cloud(demo, T_world_demo, 1024, rng)
    z = descriptor(model, P_demo, T_world_demo @ demo.frame(frame_name), qp)
    errors = []
    mugs = fam.test_instances() if instances is None else instances
    for mug in tqdm(mugs, desc=f"transfer {frame_name}", disable=not progress, leave=False):
        T_world_mug = random_pose(rng, 0.3)
        P = surface_cloud(mug, T_world_mug, 1024, rng)
        res = ndf_optimize(model, P, z, qp, n_starts=n_starts, iters=iters, rng=rng)
        errors.append(grasp_error(res.best_pose, T_world_mug @ mug.frame(frame_name)))
    return _summary(errors)


def placement_transfer(target_model, demo_pair, test_pairs, T_target_obj_fn, rng: np.random.Generator,
                       n_starts: int, iters: int, label: str, progress: bool = True,
                       free_axis: int | None = None, upright: bool = False) -> dict:
    """Transfer an object-object relative pose (in-hand object placed on/in a target) to new targets.

    demo_pair / test_pairs: (in_hand_instance, target_instance); ``T_target_obj_fn(obj, target)``
    gives the ground-truth placement of the in-hand object in the target frame. The query points
    are the demo in-hand object's points near the target (its contact region), in the object's
    centroid frame; the result is scored as the pose of the demo object placed in the new target.
    ``free_axis``: a body axis of the in-hand object about which the placement is free (a round peg in a
    round hole: every turn about the peg's axis is the same placement, and no descriptor of the target
    can see it). Angle errors are then taken modulo that rotation, which leaves the tilt of the axis
    (the smallest rotation in the coset {R_err Rz(theta)} is the one that tilts the axis back), the same
    way grasp errors are taken modulo the gripper's half turn; the full angles are reported beside them.
    ``upright``: targets stand upright at a random yaw (as on a table) and the search is
    ``dof="xyz_yaw"`` about the demo's query tilt, the prior Algorithm 1 uses by default. Without
    it, targets take any rotation and the search is over SE(3); there a target with a half-turn
    symmetry (a cabinet turned over about its opening axis is the same box) makes the upside-down
    placement exactly as good as the true one to any invariant descriptor.
    """
    def target_pose() -> np.ndarray:
        if not upright:
            return random_pose(rng, 0.3)
        return make_pose(_rz(rng.uniform(-np.pi, np.pi))[:3, :3], rng.uniform(-0.3, 0.3, size=3))

    obj_d, tgt_d = demo_pair
    T_world_tgt = target_pose()
    T_world_obj = T_world_tgt @ T_target_obj_fn(obj_d, tgt_d)
    P_tgt = surface_cloud(tgt_d, T_world_tgt, 2048, rng)
    P_obj = surface_cloud(obj_d, T_world_obj, 1024, rng)
    T_world_q = centroid_frame(P_obj)
    qp = object_query_points(contact_region_points(P_obj, P_tgt), T_world_q)
    z = descriptor(target_model, P_tgt, T_world_q, qp)
    T_q_obj = invert_pose(T_world_q) @ T_world_obj
    errors, tilts, radial = [], [], []
    for _obj, tgt in tqdm(test_pairs, desc=f"transfer {label}", disable=not progress, leave=False):
        T_world_tgt = target_pose()
        P = surface_cloud(tgt, T_world_tgt, 2048, rng)
        search = {}
        if upright:
            # The reference is the demo query pose moved by the shift between the two clouds' means
            # (clouds only, as Algorithm 1's default reference); the starts turn it about every yaw.
            T_ref = T_world_q.copy()
            T_ref[:3, 3] += P.mean(0) - P_tgt.mean(0)
            search = {"dof": "xyz_yaw", "reference_pose": T_ref}
        res = ndf_optimize(target_model, P, z, qp, n_starts=n_starts, iters=iters, rng=rng, **search)
        T_pred = res.best_pose @ T_q_obj
        T_gt = T_world_tgt @ T_target_obj_fn(obj_d, tgt)
        errors.append(grasp_error(T_pred, T_gt, symmetric=False))
        if free_axis is not None:
            tilts.append(axis_tilt_deg(T_pred, T_gt, free_axis))
            # The position error across the true axis: off the hole's line by more than the clearance
            # the peg cannot go in, while an error along it is only the depth.
            d = T_pred[:3, 3] - T_gt[:3, 3]
            a = T_gt[:3, free_axis]
            radial.append(float(np.linalg.norm(d - (d @ a) * a) * 1000))
    out = _summary(errors, tilts if free_axis is not None else None)
    if free_axis is not None:
        out |= {"median_radial_mm": float(np.median(radial)), "max_radial_mm": float(np.max(radial)),
                "per_trial_radial_mm": [round(x, 2) for x in radial]}
    return out


def mug_in_cabinet(obj, cabinet) -> np.ndarray:
    """Ground truth T_cabinet_mug: bottom on the interior floor centre, handle out of the opening."""
    return cabinet.frame("interior") @ _rz(np.pi)


def frame_in_stand(frame, stand, depth: float = 0.03) -> np.ndarray:
    """Ground truth T_stand_frame: the peg tip ``depth`` metres down the hole, along the hole axis."""
    return stand.frame("hole") @ _tz(depth) @ invert_pose(frame.frame("peg_tip"))


def approach_trajectory(T_world_grasp: np.ndarray, n: int = 20, back_off: float = 0.10) -> np.ndarray:
    """(n, 4, 4) poses approaching a grasp along its z-axis from ``back_off`` metres away."""
    return np.stack([T_world_grasp @ _tz(-back_off * (1 - i / (n - 1))) for i in range(n)])


def trajectory_speed(model, rng: np.random.Generator, n_poses: int = 20, n_starts: int = 16, iters: int = 300,
                     refine_iters: int | None = None, repeats: int = 3) -> dict:
    """Batched vs sequential adaptation of a 20-pose handle approach to a held-out mug.

    ``batched`` refines by Gauss-Newton and ``sequential`` by Adam (each mode's default, the latter the
    paper's reference); ``sequential_gn`` is the sequential mode with the Gauss-Newton refiner, to show
    how much of the gain is the refiner and how much the batch; ``batched_gn_localize`` is the batched mode
    whose random-start localisation also ends in Gauss-Newton (not what the skills run: a measurement of
    what the shared localisation costs). ``refine_iters`` None: each refiner's default number of steps.
    Seconds are medians over ``repeats`` interleaved rounds."""
    fam = get_family("mug")
    demo, mug = fam.demo_instance(), fam.test_instances()[0]
    qp = gripper_query_points()
    T_world_demo = random_pose(rng, 0.3)
    P_demo = surface_cloud(demo, T_world_demo, 1024, rng)
    demo_traj = approach_trajectory(T_world_demo @ demo.frame("handle_grasp"), n_poses)
    Z = DescriptorField.build(model, P_demo, qp)
    with torch.no_grad():
        Z = Z(torch.tensor(demo_traj, dtype=torch.float32)).numpy()
    T_world_mug = random_pose(rng, 0.3)
    P = surface_cloud(mug, T_world_mug, 1024, rng)
    gt = approach_trajectory(T_world_mug @ mug.frame("handle_grasp"), n_poses)
    runs = (("batched", "batched", None, "adam"), ("sequential", "sequential", None, "adam"),
            ("sequential_gn", "sequential", "gauss_newton", "adam"),
            ("batched_gn_localize", "batched", None, "gauss_newton"))

    def run(mode: str, refiner: str | None, localize: str):
        # The same seed every time: each repeat of a mode computes the same poses, only the clock differs.
        # The kept localisations are forgotten, or every repeat after the first would reuse its solve.
        clear_localize_cache()
        return adapt_trajectory(model, P, Z, qp, demo_poses=demo_traj, mode=mode, rng=np.random.default_rng(1),
                                n_starts=n_starts, iters=iters, refine_iters=refine_iters, refiner=refiner,
                                localize_refiner=localize)

    # One untimed run first: the process's first optimisation pays one-off costs (allocator, kernels'
    # first calls) that made whichever mode ran first up to 2x slower. The modes then take turns,
    # ``repeats`` rounds, and each reports its median, so a noisy spell hits every mode alike.
    run("batched", None, "adam")
    repeats = max(int(repeats), 1)
    seconds: dict[str, list[tuple[float, float]]] = {name: [] for name, *_ in runs}
    out = {}
    for _ in range(repeats):
        for name, mode, refiner, localize in runs:
            res = run(mode, refiner, localize)
            seconds[name].append((res.seconds, res.localize_seconds))
            out[f"{name}_err_mm"] = float(np.mean(pose_distance(res.poses, gt)[0]) * 1000)
    for name, times in seconds.items():
        out[f"{name}_s"] = float(np.median([t[0] for t in times]))
        out[f"{name}_localize_s"] = float(np.median([t[1] for t in times]))
    out["repeats"] = repeats
    out["ratio"] = out["sequential_s"] / out["batched_s"]
    out["batched_vs_sequential"] = out["ratio"]  # the name for the same figure
    # The random-start localisation is the same work in both modes; this ratio is the adaptation alone.
    out["adapt_only_ratio"] = (out["sequential_s"] - out["sequential_localize_s"]) / max(
        out["batched_s"] - out["batched_localize_s"], 1e-9)
    return out


# The demos whose skill chains ``skill_speed`` adapts (every skill kind of the tabletop tasks).
SPEED_DEMOS = ("mug_handle_cabinet", "mug_rim_bin", "frame_stand")


def skill_speed(demos: tuple[str, ...] = SPEED_DEMOS, repeats: int = 3, settings=None,
                demo_dir: str | Path | None = None) -> dict:
    """Seconds per adapted skill, as ``solve`` adapts them: each shipped demo's skill chain (pick, then its
    place / insert) adapted onto the demo's own scene moved rigidly (40 deg yaw, 14 cm shift), with the
    solve's budget (:data:`nodtamp.solve.FAST_ADAPT`, corrections on) unless ``settings``
    (an ``AdaptSettings``) says otherwise.

    The encoded clouds are forgotten before each round, so a round pays what one solve pays (each cloud
    encoded once, reused by the skills after). Wall seconds and this process's CPU seconds (steadier on
    a shared machine), medians over ``repeats`` rounds; one untimed round first (first calls' set-up).
    Returns ``per_skill`` (label -> seconds, cpu_seconds), ``median``, ``max`` (wall) and ``median_cpu``.
    """
    from nodtamp.bench.paths import DEMO_DIR
    from nodtamp.digest import clear_kept
    from nodtamp.geometry import rot_z
    from nodtamp.ndf.descriptor import clear_encode_cache
    from nodtamp.perception import PointCloud
    from nodtamp.skills import AdaptSettings, adapt_skill, extract_skill, read_demo, segment_demo
    from nodtamp.solve import FAST_ADAPT

    settings = settings or AdaptSettings(n_starts=FAST_ADAPT.n_starts, iters=FAST_ADAPT.iters,
                                         refine_iters=FAST_ADAPT.refine_iters)
    A = make_pose(rot_z(0.7), np.array([0.08, -0.12, 0.0]))
    chains = []
    for name in demos:
        demo = read_demo(Path(demo_dir or DEMO_DIR) / f"{name}.npz")
        skills = [extract_skill(demo, seg, load_model) for seg in segment_demo(demo)]
        clouds = {n: PointCloud(n, c.category, c.points @ A[:3, :3].T + A[:3, 3]) for n, c in demo.clouds.items()}
        chains.append((skills, clouds))
    times: dict[str, list[tuple[float, float]]] = {}
    for r in range(max(int(repeats), 1) + 1):
        clear_encode_cache()
        clear_localize_cache()
        clear_kept()
        for skills, clouds in chains:
            state: dict = {}
            for skill in skills:
                c0 = time.process_time()
                a = adapt_skill(skill, clouds, None, state, model_provider=load_model, settings=settings)
                if r:
                    times.setdefault(skill.label, []).append((a.seconds, time.process_time() - c0))
                state = a.constraints
    per_skill = {k: {"seconds": float(np.median([t[0] for t in v])), "cpu_seconds": float(np.median([t[1] for t in v]))}
                 for k, v in times.items()}
    wall = [v["seconds"] for v in per_skill.values()]
    return {"per_skill": per_skill, "median": float(np.median(wall)), "max": float(np.max(wall)),
            "median_cpu": float(np.median([v["cpu_seconds"] for v in per_skill.values()])),
            "repeats": max(int(repeats), 1), "n_starts": settings.n_starts, "iters": settings.iters}


def speed_figures(model, seed: int = 0, repeats: int = 3) -> dict:
    """The ``speed`` figures: :func:`trajectory_speed` at the default budget (16 starts, 300 iterations), the
    same at the budget ``solve`` adapts with (``at_solve_budget``: :data:`nodtamp.solve.FAST_ADAPT`'s starts
    and iterations), and :func:`skill_speed` (``s_per_skill``). Each from its own random stream."""
    from nodtamp.solve import FAST_ADAPT

    speed = trajectory_speed(model, np.random.default_rng([seed, 1]), repeats=repeats)
    speed["at_solve_budget"] = trajectory_speed(model, np.random.default_rng([seed, 1]), n_starts=FAST_ADAPT.n_starts,
                                                iters=FAST_ADAPT.iters, repeats=repeats)
    speed["at_solve_budget"].update(n_starts=FAST_ADAPT.n_starts, iters=FAST_ADAPT.iters)
    speed["s_per_skill"] = skill_speed(repeats=repeats)
    return speed


def run_speed_benchmark(json_path: str | Path | None = None, seed: int = 0, repeats: int = 3) -> dict:
    """Only the ``speed`` figures of :func:`run_ndf_benchmark` (:func:`speed_figures`); with ``json_path``,
    merged into that file's ``speed`` (other keys kept) or written as ``{"speed": ...}``."""
    speed = speed_figures(load_model("mug"), seed, repeats)
    if json_path:
        path = Path(json_path)
        figures = json.loads(path.read_text()) if path.exists() else {}
        figures["speed"] = speed
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(figures, indent=2) + "\n")
    return speed


def run_ndf_benchmark(json_path: str | Path | None = None, seed: int = 0, quick: bool = False,
                      progress: bool = True) -> dict:
    """Run every NDF figure, print a table, optionally write JSON; returns the figures."""
    rng = np.random.default_rng(seed)
    n_starts, iters = (8, 150) if quick else (16, 300)
    t0 = time.time()
    mug_model = load_model("mug")
    figures: dict = {"quick": quick, "seed": seed, "threads": torch.get_num_threads()}
    iou = occupancy_iou_report(mug_model, "mug", seed=seed)
    figures["iou_full"], figures["iou_partial"] = iou["iou_full"], iou["iou_partial"]
    figures["invariance_error"] = invariance_error(mug_model, rng, trials=3 if quick else 10)
    transfer: dict = {}
    figures["transfer_full"] = {}
    for name, frame in (("handle", "handle_grasp"), ("rim", "rim_grasp")):
        figures["transfer_full"][name] = grasp_transfer(mug_model, frame, rng, n_starts, iters, progress)
    # transfer.handle / .rim: the demo's pick adapted by the paper's method from the tasks' own perceived
    # partial clouds of the 9 held-out mugs (MugPicking test scenes), as a plan would see them.
    from nodtamp.bench.ndf_designs import perceived_pick

    for name in ("handle", "rim"):
        transfer[name] = perceived_pick(load_model, name, range(3) if quick else range(9))
    ood = get_family("mug").ood_instances()
    figures["transfer_ood"] = {
        name: grasp_transfer(mug_model, frame, np.random.default_rng([seed, 2]), n_starts, iters, progress, ood)
        for name, frame in (("handle", "handle_grasp"), ("rim", "rim_grasp"))
    }
    cats = available_categories()
    mugs = get_family("mug")
    if "cabinet" in cats:
        demo_pair = (mugs.demo_instance(), Cabinet.for_mug(mugs.demo_instance()))
        pairs = [(m, Cabinet.for_mug(m)) for m in mugs.test_instances()]
        for key, upright in (("mug_in_cabinet", False), ("mug_in_cabinet_upright", True)):
            transfer[key] = placement_transfer(load_model("cabinet"), demo_pair, pairs, mug_in_cabinet, rng,
                                               n_starts, iters, key, progress, upright=upright)
    else:
        transfer["mug_in_cabinet"] = transfer["mug_in_cabinet_upright"] = None
    if "stand" in cats:
        d = demo_toolhang()
        tests = [toolhang_set(i, split="test") for i in range(9)]
        for key, upright in (("frame_in_stand", False), ("frame_in_stand_upright", True)):
            transfer[key] = placement_transfer(
                load_model("stand"), (d[1], d[0]), [(s[1], s[0]) for s in tests], frame_in_stand,
                rng, n_starts, iters, key, progress, free_axis=2, upright=upright)
    else:
        transfer["frame_in_stand"] = transfer["frame_in_stand_upright"] = None
    figures["transfer"] = transfer
    # Its own stream: adding or dropping a section above must not move the speed case (poses, mug).
    figures["speed"] = speed_figures(mug_model, seed, repeats=1 if quick else 3)
    figures["diagnostics"] = run_diagnostics(instances=1 if quick else 3, seed=seed)
    figures["total_s"] = time.time() - t0
    print(format_table(figures))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(figures, indent=2) + "\n")
    return figures
