"""Why a trained NDF fails on a category: how degenerate its latent is and how steady its frame is.

The decoder reads the query in an equivariant frame built from the latent (``canonical_frame``).
That frame is only as steady as the latent's directions. Two figures measure it on a model:

* the latent spectrum: singular values of the latent ``(C, 3)``, divided by the largest. A shape
  with a rotational symmetry (a box turned a half turn about an axis is the same box) can only
  give an equivariant latent whose vectors lie on that axis, so the second and third values are
  near zero and the frame's second axis is set by noise;
* the frame spread: the rotation angle between frames of the same object in the same pose, from
  different random subsamples (or partial views) of its surface. A decoder whose frame turns by
  tens of degrees between subsamples sees its own input coordinates turn with it, and cannot fit
  the occupancy.

Both need nothing but a model and shapes; ``run_diagnostics`` reports them for shipped weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time

import numpy as np
import torch

from nodtamp.errors import InvalidInputError
from nodtamp.ndf.inspect import calibrate_iso_level, occupancy_iou
from nodtamp.ndf.model import NDFConfig, NDFModel
from nodtamp.ndf.training import TrainConfig, partial_view, train
from nodtamp.ndf.weights import available_categories, load_model
from nodtamp.shapes import get_family

# The proper rotations that only flip axis signs (identity first).
_AXIS_FLIPS = [np.diag(d) for d in ((1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))]


def latent_spectrum(model: NDFModel, cloud: np.ndarray) -> np.ndarray:
    """Singular values (3,) of the latent of ``cloud`` (N, 3) metres, descending, the first = 1."""
    with torch.no_grad():
        latent = model.encode(torch.as_tensor(np.asarray(cloud), dtype=torch.float32)).latent[0]
    sv = torch.linalg.svdvals(latent.double()).numpy()
    return sv / max(sv[0], 1e-12)


def canonical_frame(model: NDFModel, cloud: np.ndarray) -> np.ndarray:
    """The decoder's frame F (3, 3) (columns: world directions) for ``cloud`` (N, 3) metres."""
    with torch.no_grad():
        enc = model.encode(torch.as_tensor(np.asarray(cloud), dtype=torch.float32))
        return model.decoder_frame(enc)[0].double().numpy()


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (deg) of the rotation taking R_a to R_b (both 3x3 rotations)."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def frame_spread_deg(model: NDFModel, surface: np.ndarray, rng: np.random.Generator, resamples: int = 8,
                     n_points: int = 512, partial: bool = False) -> list[float]:
    """Angles (deg) between the frame of the first subsample of ``surface`` (M, 3) and each later one.

    All subsamples come from the same surface in the same pose: ``n_points`` drawn at random (from
    a partial view of 2 cameras when ``partial``), so any angle is the frame's own noise. For a
    ``frame="pca"`` model the angle is taken up to the axes' signs, which its decoder ignores.
    """
    surface = np.asarray(surface, dtype=np.float64)
    if surface.ndim != 2 or surface.shape[1] != 3 or len(surface) < n_points:
        raise InvalidInputError("surface", f"shape {surface.shape}", f"(M, 3) with M >= n_points = {n_points}")
    if resamples < 2:
        raise InvalidInputError("resamples", resamples, "an integer >= 2")
    frames = []
    for _ in range(resamples):
        src = partial_view(surface, rng, n_cameras=2) if partial else surface
        frames.append(canonical_frame(model, src[rng.choice(len(src), n_points, replace=len(src) < n_points)]))
    # A "pca" decoder reads unsigned coordinates, so axes that differ only in sign are the same frame to it.
    flips = _AXIS_FLIPS if model.cfg.frame == "pca" else _AXIS_FLIPS[:1]
    return [min(rotation_angle_deg(frames[0] @ S, f) for S in flips) for f in frames[1:]]


def run_diagnostics(categories: list[str] | None = None, instances: int = 3, seed: int = 0,
                    provider: object = None) -> dict:
    """Per shipped category: ``{cat: {"latent_spectrum": [1, s2, s3], "frame_spread_deg": {"full":
    {"median", "max"}, "partial": {...}}}}`` over the first ``instances`` held-out shapes. ``provider``:
    category -> model (default: the shipped weights)."""
    out = {}
    for cat in categories or available_categories():
        model = (provider or load_model)(cat)
        rng = np.random.default_rng(seed)
        spectra, full, part = [], [], []
        for inst in get_family(cat).test_instances()[:instances]:
            surface = np.asarray(inst.mesh().sample(8192, seed=int(rng.integers(2**31))))
            spectra.append(latent_spectrum(model, surface[:1024]))
            full += frame_spread_deg(model, surface, rng)
            part += frame_spread_deg(model, surface, rng, partial=True)
        out[cat] = {
            "latent_spectrum": [round(float(v), 3) for v in np.mean(spectra, axis=0)],
            "frame_spread_deg": {
                "full": {"median": float(np.median(full)), "max": float(np.max(full))},
                "partial": {"median": float(np.median(part)), "max": float(np.max(part))},
            },
        }
    return out


def resample_iou(model: NDFModel, instance, resamples: int = 5, n_points: int = 1024, seed: int = 0) -> list[float]:
    """Occupancy IoU of one shape in one pose on the same queries, from ``resamples`` random subsamples of
    ``n_points`` of its surface: how much of an IoU figure is the cloud sample rather than the model."""
    if resamples < 1:
        raise InvalidInputError("resamples", resamples, "an integer >= 1")
    surface = np.asarray(instance.mesh().sample(20000, seed=seed))
    out = []
    for k in range(resamples):
        cloud = surface[np.random.default_rng([seed, k]).choice(len(surface), n_points, replace=False)]
        out.append(occupancy_iou(model, instance, cloud, np.random.default_rng([seed, 100])))  # same pose, queries
    return out


def single_shape_fit(category: str, index: int = 1, steps: int = 1500, batch_size: int = 4, poses: int = 4,
                     run_dir: str | None = None, seed: int = 0, progress: bool = False, **model_overrides) -> dict:
    """Fit the NDF architecture to ONE training instance alone (full clouds, no scale jitter) and score its
    IoU on that same shape in ``poses`` random poses and subsamples: a ceiling for what the architecture's
    global latent reaches on the shape, which separates capacity from multi-shape underfitting.
    ``model_overrides``: ``NDFConfig`` fields (e.g. ``hidden=192``, ``fourier_scale=15.0``). Returns
    ``{"instance", "wall_m", "steps", "train_s", "iso_level_m", "iou", "iou_mean"}``."""
    instances = get_family(category).train_instances()
    if not 0 <= index < len(instances):
        raise InvalidInputError("index", index, f"0 .. {len(instances) - 1} (the {category} training instances)")
    inst = instances[index]
    cfg = TrainConfig(category=category, steps=steps, batch_size=batch_size, partial_fraction=0.0,
                      scale_jitter=(1.0, 1.0), views_per_instance=1, seed=seed,
                      model=NDFConfig(**model_overrides))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nodtamp-fit-one-") as tmp:
        model = train(cfg, run_dir or tmp, instances=[inst], progress=progress)
    train_s = time.perf_counter() - t0
    level, _ = calibrate_iso_level(model, [inst], seed=seed, levels_m=np.linspace(-0.001, 0.004, 11))
    model.cfg = dataclasses.replace(model.cfg, iso_level_m=level)
    rng = np.random.default_rng([seed, 3])
    ious = []
    for _ in range(poses):
        surface = np.asarray(inst.mesh().sample(4096, seed=int(rng.integers(2**31))))
        ious.append(occupancy_iou(model, inst, surface[rng.choice(4096, 1024, replace=False)], rng))
    return {"instance": inst.name, "wall_m": getattr(inst, "wall", None), "steps": steps, "train_s": train_s,
            "iso_level_m": level, "iou": ious, "iou_mean": float(np.mean(ious))}


def descriptor_noise(model: NDFModel, seed: int = 1, samples: int = 4, n_points: int = 2000, subsets: int = 32,
                     subset_points: int = 512) -> dict:
    """How steady the demo mug's handle-grasp descriptor (unit descriptors, distances 0-2) is on ``model``:

    * ``resample``: between ``samples`` surface samples of ``n_points`` of the same mug in the same pose
      (distances to the first sample);
    * ``moves``: on the first sample, the grasp moved 1 cm along x, 1 cm along z, turned 30 deg about z;
    * ``other_mugs``: each held-out mug's full cloud at its own handle grasp, against the first sample;
    * ``latent_change`` (relative) and ``frame_turn_deg`` of the encoding between the samples;
    * ``subset_mean``: the same as ``resample`` with each sample encoded as the mean latent of ``subsets``
      random ``subset_points``-point subsets of it (averaging within one sample);
    * ``centre_shift``: the descriptor moved by shifting the cloud's centre 2 mm, all else equal.
    """
    from nodtamp.bench.metrics import surface_cloud
    from nodtamp.geometry import axis_angle_to_matrix, make_pose
    from nodtamp.ndf.descriptor import DescriptorField, gripper_query_points

    rng = np.random.default_rng(seed)
    mugs = get_family("mug")
    demo = mugs.demo_instance()
    qp = torch.as_tensor(gripper_query_points(), dtype=torch.float32)
    G = demo.frame("handle_grasp")

    def encode(P: np.ndarray, k: int = 0):
        pts = torch.as_tensor(P, dtype=torch.float32)
        with torch.no_grad():
            if not k:
                return model.encode(pts)
            idx = np.stack([rng.choice(len(P), subset_points, replace=False) for _ in range(k)])
            enc = model.encode(pts[torch.as_tensor(idx)])
            mean = dataclasses.replace(enc, latent=enc.latent.mean(0, keepdim=True), centre=pts.mean(0, keepdim=True))
            return model.settle_frame(mean, pts)

    def z(enc, T: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            field = DescriptorField(model=model, encoded=enc, query_points=qp)
            return field(torch.as_tensor(T, dtype=torch.float32)).numpy()

    clouds = [surface_cloud(demo, np.eye(4), n_points, rng) for _ in range(samples)]
    encs = [encode(P) for P in clouds]
    z0 = z(encs[0], G)
    moves = [make_pose(np.eye(3), [0.01, 0.0, 0.0]), make_pose(np.eye(3), [0.0, 0.0, 0.01]),
             make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(30.0)])), [0.0, 0.0, 0.0])]
    F0 = model.decoder_frame(encs[0])[0].detach().numpy()
    sub = [z(encode(P, subsets), G) for P in clouds]
    shifted = dataclasses.replace(encs[0], centre=encs[0].centre + torch.tensor([[0.002, 0.0, 0.0]]))
    r = lambda xs: [round(float(x), 3) for x in xs]  # noqa: E731
    return {
        "resample": r(np.linalg.norm(z(e, G) - z0) for e in encs[1:]),
        "moves": r(np.linalg.norm(z(encs[0], G @ M) - z0) for M in moves),
        "other_mugs": r(np.linalg.norm(z(encode(surface_cloud(m, np.eye(4), n_points, rng)), m.frame("handle_grasp"))
                                       - z0) for m in mugs.test_instances()),
        "latent_change": r(float((e.latent - encs[0].latent).norm() / encs[0].latent.norm()) for e in encs[1:]),
        "frame_turn_deg": r(rotation_angle_deg(F0, model.decoder_frame(e)[0].detach().numpy()) for e in encs[1:]),
        "subset_mean": r(np.linalg.norm(x - sub[0]) for x in sub[1:]),
        "centre_shift_2mm": round(float(np.linalg.norm(z(shifted, G) - z0)), 3),
    }


def search_or_field(seeds: range = range(9), budgets: tuple[tuple[int, int], ...] = ((8, 80), (32, 300)),
                    grasp: str = "handle", provider: object = None) -> list[dict]:
    """Per MugPicking test scene: the paper's grasp (every correction off, SE(3) search) at each optimiser
    budget (starts, iterations) -- its descriptor distance, TCP error (mm, deg) -- and the true grasp's
    descriptor distance. A wrong grasp scoring below the truth at every budget is the field's error; one
    that a larger budget moves to the truth is the search's. ``provider``: category -> model (default: the
    shipped weights)."""
    from nodtamp.bench.metrics import grasp_error
    from nodtamp.bench.skills import _truth_loss, demo_pick, perceived_mug_scene
    from nodtamp.skills import AdaptSettings, Corrections, adapt_skill

    provider = provider or load_model
    pick = demo_pick(provider, grasp)
    rows = []
    for seed in seeds:
        with perceived_mug_scene(seed, grasp) as (_, clouds, _, G):
            pass  # the clouds and the true grasp are all it scores; the scene closes
        truth = _truth_loss(provider, pick, np.array(clouds["mug"].points, dtype=float), G)
        row: dict = {"seed": seed, "truth_loss": round(truth, 3)}
        for n_starts, iters in budgets:
            s = AdaptSettings(n_starts=n_starts, iters=iters, corrections=Corrections.off())
            a = adapt_skill(pick, clouds, model_provider=provider, settings=s)
            mm, deg = grasp_error(a.T_world_grasp, G)
            row[f"{n_starts}x{iters}"] = {"loss": round(float(a.losses[-1]), 3), "mm": round(mm, 1),
                                          "deg": round(deg, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def flipped_reading(seeds: range = range(9), grasp: str = "handle", provider: object = None,
                    budget: tuple[int, int] | None = None) -> list[dict]:
    """Per MugPicking test scene: the paper's grasp (every correction off, solve's SE(3) budget) from the
    perceived cloud read in its settled frame and in that frame turned half a turn about its first axis
    (the demo's features unchanged): descriptor distance and TCP error (mm, deg) of each. Whether the
    descriptor distance could choose between the two readings of a field that reads a cloud either way up.
    ``provider``: category -> model (default: the shipped weights); ``budget``: (starts, iterations)
    instead of solve's."""
    from unittest import mock

    import nodtamp.ndf.model as ndf_model
    from nodtamp.bench.metrics import grasp_error
    from nodtamp.bench.skills import demo_pick, perceived_mug_scene
    from nodtamp.ndf.descriptor import clear_encode_cache
    from nodtamp.ndf.frame_fit import fit_spin, turn_about_first_axis
    from nodtamp.ndf.trajectory import clear_localize_cache
    from nodtamp.skills import AdaptSettings, Corrections, adapt_skill
    from nodtamp.solve import FAST_ADAPT

    provider = provider or load_model
    n_starts, iters = budget or (FAST_ADAPT.n_starts_se3 or FAST_ADAPT.n_starts,
                                 FAST_ADAPT.iters_se3 or FAST_ADAPT.iters)
    settings = AdaptSettings(n_starts=n_starts, iters=iters, corrections=Corrections.off())
    half_turn = turn_about_first_axis(torch.tensor([np.pi]))[0].float()
    pick = demo_pick(provider, grasp)  # the demo's features in the settled frame, as solve has them
    rows = []
    for seed in seeds:
        with perceived_mug_scene(seed, grasp) as (_, clouds, mug, G):
            pass  # the clouds and the true grasp are all it scores
        row: dict = {"seed": seed, "mug": mug.name}
        for reading, turn in (("settled", None), ("turned", half_turn)):
            clear_encode_cache()
            clear_localize_cache()  # both caches hold results of the other reading
            fit = fit_spin if turn is None else (lambda *a, t=turn: fit_spin(*a) @ t)
            with mock.patch.object(ndf_model, "fit_spin", fit):
                a = adapt_skill(pick, clouds, model_provider=provider, settings=settings)
            mm, deg = grasp_error(a.T_world_grasp, G)
            row[reading] = {"loss": round(float(a.losses[-1]), 3), "mm": round(mm, 1), "deg": round(deg, 1)}
        clear_encode_cache()
        clear_localize_cache()
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def perceived_vs_full(seeds: range = range(9), provider: object = None) -> dict:
    """Per MugPicking test scene: the handle grasp's descriptor distance (unit descriptors, 0-2) at the true
    grasp between the demo's and the scene's perceived clouds (``truth``), between the demo's perceived
    cloud and a full surface sample of the scene's mug in its pose (``demo_vs_full``), and between the
    scene's perceived cloud and that full sample (``perceived_vs_full``: what the partial view alone
    moves), with their medians."""
    from nodtamp.bench.metrics import surface_cloud
    from nodtamp.bench.skills import demo_pick, perceived_mug_scene
    from nodtamp.ndf import descriptor

    provider = provider or load_model
    pick = demo_pick(provider, "handle")
    model = provider("mug")
    z_demo = np.asarray(pick.features[-1]).reshape(-1)
    rng = np.random.default_rng(0)
    rows: dict[str, list[float]] = {"truth": [], "demo_vs_full": [], "perceived_vs_full": []}
    for seed in seeds:
        with perceived_mug_scene(seed) as (b, clouds, mug, G):
            full = surface_cloud(mug, b.world.get_pose("mug"), 2000, rng)
        z_p = descriptor(model, np.array(clouds["mug"].points, dtype=float), G[None], pick.query_points).reshape(-1)
        z_f = descriptor(model, full, G[None], pick.query_points).reshape(-1)
        for key, d in (("truth", z_p - z_demo), ("demo_vs_full", z_f - z_demo), ("perceived_vs_full", z_p - z_f)):
            rows[key].append(round(float(np.linalg.norm(d)), 3))
    return {**rows, **{f"median_{k}": round(float(np.median(v)), 3) for k, v in list(rows.items())}}


def main(argv: list[str] | None = None) -> None:
    """``python -m nodtamp.bench.ndf_diagnostics COMMAND``: fit-one, resample-iou, descriptor-noise, search-or-field,
    frame-spread, perceived-vs-full, flipped-reading."""
    ap = argparse.ArgumentParser(prog="python -m nodtamp.bench.ndf_diagnostics",
                                 description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    fit = sub.add_parser("fit-one", help="fit the architecture to one training shape, IoU on it")
    fit.add_argument("--category", default="mug")
    fit.add_argument("--index", type=int, default=1)
    fit.add_argument("--steps", type=int, default=1500)
    fit.add_argument("--hidden", type=int, default=None)
    fit.add_argument("--fourier-scale", type=float, default=None)
    res = sub.add_parser("resample-iou", help="IoU of the shipped weights over cloud resamples, per shape")
    res.add_argument("--category", default="mug")
    res.add_argument("--split", choices=("train", "test"), default="test")
    res.add_argument("--count", type=int, default=3)
    noise = sub.add_parser("descriptor-noise", help="how steady the demo grasp's descriptor is over resamples")
    noise.add_argument("--weights", default=None, metavar="FOLDER", help="a weights folder (default: shipped)")
    sof = sub.add_parser("search-or-field", help="the paper's grasp at two optimiser budgets against the truth")
    sof.add_argument("--seeds", type=int, default=9, help="MugPicking test scenes 0..N-1")
    sof.add_argument("--grasp", choices=("handle", "rim"), default="handle")
    sof.add_argument("--weights", default=None, metavar="FOLDER", help="a weights folder (default: shipped)")
    spread = sub.add_parser("frame-spread", help="latent spectrum and decoder-frame spread over resamples")
    spread.add_argument("--category", default="mug")
    spread.add_argument("--weights", default=None, metavar="FOLDER", help="a weights folder (default: shipped)")
    pvf = sub.add_parser("perceived-vs-full", help="the true grasp's descriptor: perceived against full clouds")
    pvf.add_argument("--weights", default=None, metavar="FOLDER", help="a weights folder (default: shipped)")
    flip = sub.add_parser("flipped-reading", help="the paper's grasp from each cloud read either way up")
    flip.add_argument("--grasp", choices=("handle", "rim"), default="handle")
    flip.add_argument("--weights", default=None, metavar="FOLDER", help="a weights folder (default: shipped)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.cmd == "perceived-vs-full":
        from nodtamp.ndf.weights import folder_provider

        print(json.dumps(perceived_vs_full(provider=folder_provider(args.weights) if args.weights else None)))
    elif args.cmd == "flipped-reading":
        from nodtamp.ndf.weights import folder_provider

        flipped_reading(grasp=args.grasp, provider=folder_provider(args.weights) if args.weights else None)
    elif args.cmd == "search-or-field":
        from nodtamp.ndf.weights import folder_provider

        provider = folder_provider(args.weights) if args.weights else None
        search_or_field(range(args.seeds), grasp=args.grasp, provider=provider)
    elif args.cmd == "frame-spread":
        from nodtamp.ndf.weights import folder_provider

        provider = folder_provider(args.weights) if args.weights else None
        print(json.dumps(run_diagnostics([args.category], provider=provider)))
    elif args.cmd == "descriptor-noise":
        from nodtamp.ndf.weights import folder_provider

        model = folder_provider(args.weights)("mug") if args.weights else load_model("mug")
        print(json.dumps(descriptor_noise(model), indent=1))
    elif args.cmd == "fit-one":
        over = {k: v for k, v in (("hidden", args.hidden), ("fourier_scale", args.fourier_scale)) if v is not None}
        print(json.dumps(single_shape_fit(args.category, args.index, args.steps, progress=True, **over), indent=1))
    else:
        fam, model = get_family(args.category), load_model(args.category)
        insts = fam.test_instances() if args.split == "test" else fam.train_instances()
        for inst in insts[: args.count]:
            print(inst.name, getattr(inst, "wall", None), [round(x, 3) for x in resample_iou(model, inst)])


if __name__ == "__main__":
    main()
