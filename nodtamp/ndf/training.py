"""Training an NDF on the occupancy of procedural shapes (CPU-sized), with resumable checkpoints.

Data per step: B shape instances of one category, each as a point cloud (the full surface, or
a partial view as one to three cameras would see it), plus query points with exact occupancy
labels from the analytic shape; cloud and queries go through the same random rotation, scale and
translation, so the model learns occupancy in the cloud's own frame at any pose.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import ConvexHull, cKDTree
from tqdm import tqdm

from nodtamp.errors import InvalidInputError
from nodtamp.geometry import random_rotation
from nodtamp.ndf.model import NDFConfig, NDFModel
from nodtamp.ndf.weights import load_checkpoint


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (all defaults are what the shipped weights used)."""

    category: str
    steps: int = 6000
    batch_size: int = 8
    cloud_points: int = 512
    query_points: int = 1024
    lr: float = 1e-3
    lr_final: float = 1e-4
    partial_fraction: float = 0.5
    scale_jitter: tuple[float, float] = (0.85, 1.15)
    cloud_noise_m: float = 0.002
    surface_samples: int = 8192
    views_per_instance: int = 48
    checkpoint_every: int = 250
    sdf_truncation_m: float = 0.02
    sdf_weight: float = 1.0
    seed: int = 0
    model: NDFConfig = field(default_factory=NDFConfig)
    # Descriptor consistency: each cloud of a batch gets a second, independent view of the same shape in
    # the same pose (another subsample, partial view and noise); at consistency_queries of the batch's
    # queries, a contrastive (InfoNCE) loss with temperature consistency_temperature asks each query's
    # descriptor from one view to be nearer the same query's from the other view than any other query's,
    # added with consistency_weight. Measured on the shipped mug field: two surface samples of one mug,
    # same pose, moved the grasp's descriptor by 0.14-0.45 -- as much as another mug does. A plain squared
    # distance between the views instead shrank every distance alike (1 cm and 30 degrees away from the
    # grasp 0.3 -> 0.05 within 250 steps): the field turned blind, not consistent.
    consistency_weight: float = 0.0
    consistency_queries: int = 256
    consistency_temperature: float = 0.1
    # A weights file (<category>.pt) the run starts from instead of a random initialisation (fine-tuning).
    init_from: str | None = None
    # The fraction of each instance's partial views drawn as a tabletop rig sees an upright object
    # (:func:`tabletop_view`) instead of from random directions. The tasks' clouds are such views, and
    # measured on the shipped mug field (trained on random views only), the true grasp's descriptor moves
    # 0.29-0.94 between a test mug's perceived cloud and its full surface -- more than between mugs.
    tabletop_views: float = 0.0
    # Shape instances trained on: None, the family's fixed training split (24); more are drawn from the
    # family's sampler, each held out from the test split (``Family.more_train_instances``). The paper
    # trains on ShapeNet's hundreds; 24 procedural mugs left a wide, squat held-out mug outside the span
    # of the training radii, and the shipped field read its perceived cloud turned half a turn.
    train_instances: int | None = None

    def to_dict(self) -> dict:
        """Plain containers only (as stored in checkpoints and the weights' JSON)."""
        d = asdict(self)
        d["scale_jitter"] = list(self.scale_jitter)
        return d


def hidden_point_removal(points: np.ndarray, viewpoint: np.ndarray, gamma: float = 3.0) -> np.ndarray:
    """Indices of ``points`` (M, 3) visible from ``viewpoint`` (3,) (Katz et al. 2007 spherical flip).

    Cheaper than ray casting and exact enough for training-time partial views.
    """
    p = points - viewpoint
    norm = np.linalg.norm(p, axis=1, keepdims=True)
    radius = norm.max() * (10.0**gamma)
    flipped = p + 2 * (radius - norm) * p / norm
    hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
    vis = hull.vertices
    return vis[vis < len(points)]


def partial_view(points: np.ndarray, rng: np.random.Generator, n_cameras: int = 1,
                 distance: float | None = None) -> np.ndarray:
    """Surface points (M, 3) seen by ``n_cameras`` cameras at random directions around the centroid.

    distance: camera distance from the centroid in metres (default: 4x the cloud's extent).
    """
    centre = points.mean(0)
    if distance is None:
        distance = 4.0 * float(np.max(points.max(0) - points.min(0)))
    keep: set[int] = set()
    for _ in range(n_cameras):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        keep.update(hidden_point_removal(points, centre + distance * d).tolist())
    return points[np.fromiter(keep, dtype=int)]


def tabletop_view(points: np.ndarray, rng: np.random.Generator, n_cameras: int = 4,
                  elevation_deg: tuple[float, float] = (30.0, 70.0), distance: float | None = None,
                  floor_m: float = 0.003) -> np.ndarray:
    """Surface points (M, 3), object frame (z up, base on z = 0 as the shapes stand), seen by ``n_cameras``
    cameras above the base plane (elevations uniform in ``elevation_deg``, azimuths at random) as a
    tabletop rig sees an object standing on the table: points within ``floor_m`` of the base rest on
    the table and are hidden with the underside.

    distance: camera distance from the centroid in metres (default: 8x the cloud's extent).
    """
    centre = points.mean(0)
    if distance is None:
        distance = 8.0 * float(np.max(points.max(0) - points.min(0)))
    above = np.flatnonzero(points[:, 2] > points[:, 2].min() + floor_m)
    pts = points[above]
    keep: set[int] = set()
    for _ in range(n_cameras):
        az, el = rng.uniform(0.0, 2 * np.pi), np.radians(rng.uniform(*elevation_deg))
        d = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        keep.update(hidden_point_removal(pts, centre + distance * d).tolist())
    return pts[np.fromiter(keep, dtype=int)]


class OccupancyDataset:
    """Shape instances of one category with cached surface samples and partial views."""

    def __init__(self, instances: list, cfg: TrainConfig, rng: np.random.Generator):
        if not instances:
            raise InvalidInputError("instances", "an empty list", "at least one shape instance")
        self.instances = instances
        self.cfg = cfg
        self.surfaces: list[np.ndarray] = []
        self.views: list[list[np.ndarray]] = []
        self.bounds: list[tuple[np.ndarray, np.ndarray]] = []
        self.trees: list[cKDTree] = []
        for inst in tqdm(instances, desc=f"sampling {cfg.category} surfaces/views", leave=False):
            mesh = inst.mesh()
            surface = np.asarray(mesh.sample(cfg.surface_samples, seed=int(rng.integers(2**31))), dtype=np.float64)
            self.surfaces.append(surface)
            # Unsigned distance to the surface from a dense sample (spacing ~1-2 mm), signed by the
            # exact occupancy: the smooth regression target that makes the trunk learn geometry early.
            dense = np.asarray(mesh.sample(4 * cfg.surface_samples, seed=int(rng.integers(2**31))))
            self.trees.append(cKDTree(np.vstack([surface, dense])))
            n_table = int(round(cfg.tabletop_views * cfg.views_per_instance))
            self.views.append(
                [partial_view(surface, rng, n_cameras=int(rng.integers(1, 4)))
                 for _ in range(cfg.views_per_instance - n_table)]
                + [tabletop_view(surface, rng, n_cameras=int(rng.integers(2, 5))) for _ in range(n_table)]
            )
            lo, hi = mesh.bounds
            self.bounds.append((lo - 0.03, hi + 0.03))

    def _view(self, i: int, rng: np.random.Generator) -> np.ndarray:
        """One training cloud (N, 3) of instance i: a partial view or the whole surface, subsampled, noisy."""
        cfg = self.cfg
        if rng.random() < cfg.partial_fraction:
            src = self.views[i][int(rng.integers(len(self.views[i])))]
        else:
            src = self.surfaces[i]
        cloud = src[rng.integers(len(src), size=cfg.cloud_points)]
        return cloud + rng.normal(scale=rng.uniform(0, cfg.cloud_noise_m), size=cloud.shape)

    def sample_batch(self, rng: np.random.Generator, pairs: bool = False) -> tuple[torch.Tensor, ...]:
        """clouds (B, N, 3), queries (B, Q, 3), occupancy (B, Q) in {0, 1}, truncated signed distance
        (B, Q); metres, randomly posed. ``pairs``: also second clouds (B, N, 3), another view of each
        shape in the same pose (for the consistency term)."""
        cfg = self.cfg
        clouds, queries, labels, sdfs, seconds = [], [], [], [], []
        for _ in range(cfg.batch_size):
            i = int(rng.integers(len(self.instances)))
            cloud = self._view(i, rng)
            second = self._view(i, rng) if pairs else None
            n_uniform = cfg.query_points * 2 // 5
            lo, hi = self.bounds[i]
            uniform = rng.uniform(lo, hi, size=(n_uniform, 3))
            n_near = cfg.query_points - n_uniform
            base = self.surfaces[i][rng.integers(len(self.surfaces[i]), size=n_near)]
            sigma = np.where(rng.random(n_near) < 0.5, 0.003, 0.01)[:, None]
            near = base + rng.normal(size=base.shape) * sigma
            q = np.vstack([uniform, near])
            occ = self.instances[i].occupancy(q)
            dist = self.trees[i].query(q)[0]
            sdf = np.clip(np.where(occ, -dist, dist), -cfg.sdf_truncation_m, cfg.sdf_truncation_m)
            R = random_rotation(rng)
            s = rng.uniform(*cfg.scale_jitter)
            t = rng.uniform(-0.3, 0.3, size=3)
            clouds.append(s * cloud @ R.T + t)
            queries.append(s * q @ R.T + t)
            labels.append(occ)
            sdfs.append(s * sdf)
            if pairs:
                seconds.append(s * second @ R.T + t)
        f32 = torch.float32
        out = tuple(torch.tensor(np.stack(x), dtype=f32) for x in (clouds, queries, labels, sdfs))
        return (*out, torch.tensor(np.stack(seconds), dtype=f32)) if pairs else out


def _lr_at(step: int, cfg: TrainConfig) -> float:
    """Cosine decay from lr to lr_final."""
    frac = min(step / max(cfg.steps, 1), 1.0)
    return cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + np.cos(np.pi * frac))


def check_device(device: str) -> torch.device:
    """``device`` ("cpu" or "cuda[:i]") as a torch device; InvalidInputError when CUDA is asked for and absent."""
    if not isinstance(device, str) or device.split(":")[0] not in ("cpu", "cuda"):
        raise InvalidInputError("device", repr(device), "'cpu' or 'cuda'")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InvalidInputError("device", repr(device), f"'cpu' (this torch {torch.__version__} sees no CUDA device)")
    return torch.device(device)


def train(cfg: TrainConfig, run_dir: Path, instances: list | None = None, progress: bool = True,
          device: str = "cpu") -> NDFModel:
    """Train (or resume) an NDF for ``cfg.category``; checkpoints go to ``run_dir/checkpoint.pt``.

    Resuming restores model, optimiser, step and random state, so an interrupted run continues
    where it stopped on the same sample bank (surfaces and partial views have their own seed).
    ``device``: where the steps run ("cpu" or "cuda"); checkpoints and the returned model are on the CPU.
    """
    dev = check_device(device)
    for name in ("steps", "batch_size", "cloud_points", "query_points"):
        if getattr(cfg, name) < 1:
            raise InvalidInputError(f"TrainConfig.{name}", getattr(cfg, name), "an integer >= 1")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = NDFModel(cfg.model)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    step, elapsed = 0, 0.0
    ckpt_path = run_dir / "checkpoint.pt"
    if ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        # Fields a checkpoint predates take their defaults (the design they were added beside).
        saved = {**NDFConfig().to_dict(), **ckpt.get("train_config", {}).get("model", {})}
        wanted = cfg.model.to_dict()
        if saved != wanted:
            changed = sorted(k for k in saved if saved[k] != wanted.get(k))
            raise InvalidInputError(f"the model config of {ckpt_path}", f"differs in {changed}",
                                    "the same model config to resume it (or another --run-dir)")
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, elapsed = ckpt["step"], ckpt["elapsed_s"]
        rng.bit_generator.state = ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
    elif cfg.init_from:
        model.load_state_dict(_initial_state(cfg))
    if step >= cfg.steps:  # finished run: nothing to sample or train
        model.eval()
        return model
    if instances is None:
        # Local: ``nodtamp.ndf`` exports ``train``, and the planner that imports the package must not load
        # the procedural shapes (training data is the only reason this package reads them).
        from nodtamp.shapes import get_family

        family = get_family(cfg.category)
        instances = (family.train_instances() if cfg.train_instances is None
                     else family.more_train_instances(cfg.train_instances))
    # The sample bank has its own seed so a resumed run sees the same surfaces and views.
    data = OccupancyDataset(instances, cfg, np.random.default_rng([cfg.seed, 1]))
    model.to(dev)
    for state in opt.state.values():  # a resumed optimiser's moments follow the model
        for k, v in state.items():
            if isinstance(v, torch.Tensor) and v.ndim > 0:
                state[k] = v.to(dev)
    log = (run_dir / "log.jsonl").open("a")
    model.train()
    bar = tqdm(total=cfg.steps, initial=step, desc=f"train-ndf {cfg.category}", disable=not progress)
    t_start = time.time() - elapsed
    loss_avg, acc_avg, bce_avg = None, None, None
    pairs = cfg.consistency_weight > 0
    cons_avg = None
    while step < cfg.steps:
        batch = [x.to(dev) for x in data.sample_batch(rng, pairs=pairs)]
        clouds, queries, labels, sdf = batch[:4]
        for group in opt.param_groups:
            group["lr"] = float(_lr_at(step, cfg))  # a Python float: checkpoints hold plain values only
        if pairs:
            idx = torch.randperm(queries.shape[1], device=dev)[: cfg.consistency_queries]
            logits, sdf_pred, desc = model(clouds, queries, descriptors=True)
            desc_b = model.point_descriptors(model.encode(batch[4]), queries[:, idx])
            cons = contrastive_consistency(desc[:, idx], desc_b, cfg.consistency_temperature)
            cons_avg = cons.item() if cons_avg is None else 0.98 * cons_avg + 0.02 * cons.item()
        else:
            logits, sdf_pred = model(clouds, queries)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels)
        loss = bce
        # L1 on the truncated signed distance, in units of the truncation so both terms are O(1).
        loss = loss + cfg.sdf_weight * (sdf_pred - sdf).abs().mean() / cfg.sdf_truncation_m
        if pairs:
            loss = loss + cfg.consistency_weight * cons
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        acc = ((logits > 0).float() == labels).float().mean().item()
        loss_avg = loss.item() if loss_avg is None else 0.98 * loss_avg + 0.02 * loss.item()
        acc_avg = acc if acc_avg is None else 0.98 * acc_avg + 0.02 * acc
        bce_avg = bce.item() if bce_avg is None else 0.98 * bce_avg + 0.02 * bce.item()
        bar.update(1)
        bar.set_postfix(loss=f"{loss_avg:.4f}", bce=f"{bce_avg:.4f}", acc=f"{acc_avg:.4f}")
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            elapsed = time.time() - t_start
            torch.save(
                {
                    "model": {k: v.cpu() for k, v in model.state_dict().items()},
                    "optimizer": _cpu_state(opt.state_dict()),
                    "step": step,
                    "elapsed_s": elapsed,
                    "rng": rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(),
                    "train_config": cfg.to_dict(),
                },
                ckpt_path,
            )
            log.write(json.dumps({"step": step, "loss": loss_avg, "bce": bce_avg, "acc": acc_avg,
                                  "consistency": cons_avg, "elapsed_s": elapsed}) + "\n")
            log.flush()
    bar.close()
    log.close()
    model.cpu()
    model.eval()
    return model


def contrastive_consistency(d_a: torch.Tensor, d_b: torch.Tensor, temperature: float) -> torch.Tensor:
    """InfoNCE between two views' unit descriptors (B, Q, D) at the same Q queries: query q of view a
    should be most similar to query q of view b (both directions averaged). 0 is unreachable; log(Q) is
    chance."""
    sim = d_a @ d_b.transpose(1, 2) / temperature  # (B, Q, Q)
    target = torch.arange(sim.shape[1], device=sim.device).expand(sim.shape[0], -1)
    ce = torch.nn.functional.cross_entropy
    return 0.5 * (ce(sim.transpose(1, 2).flatten(0, 1), target.flatten()) + ce(sim.flatten(0, 1), target.flatten()))


def _initial_state(cfg: TrainConfig) -> dict:
    """The state dict of ``cfg.init_from``, a weights file of this category and architecture."""
    from nodtamp.ndf.weights import read_weights

    model = read_weights(Path(cfg.init_from), cfg.category)
    if model.cfg.to_dict() | {"iso_level_m": 0.0} != cfg.model.to_dict() | {"iso_level_m": 0.0}:
        raise InvalidInputError("init_from", cfg.init_from, f"weights of the model config {cfg.model}")
    return model.state_dict()


def _cpu_state(state: object) -> object:
    """An optimiser state dict with every tensor on the CPU (checkpoints load anywhere)."""
    if isinstance(state, torch.Tensor):
        return state.cpu()
    if isinstance(state, dict):
        return {k: _cpu_state(v) for k, v in state.items()}
    if isinstance(state, list):
        return [_cpu_state(v) for v in state]
    return state
