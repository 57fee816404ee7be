"""Model inspection: the occupancy quality of a trained NDF on procedural shapes (full and partial clouds).

Scored against the shapes' exact occupancy, so this module reads ``nodtamp.shapes`` (like training, it is
never on the planner's path): the IoU a training run reports, and the iso-level calibrated after it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from nodtamp.geometry import random_rotation
from nodtamp.ndf.model import NDFModel
from nodtamp.ndf.training import partial_view
from nodtamp.shapes import get_family


def occupancy_iou(model: NDFModel, instance, cloud_obj: np.ndarray, rng: np.random.Generator,
                  n_query: int = 40000, pad: float = 0.01) -> float:
    """IoU of predicted vs exact occupancy on uniform points in the padded bounding box.

    cloud_obj: (N, 3) observed points in the object frame; cloud and queries get the same random
    rotation and translation, so this also exercises the model's pose invariance.
    """
    lo, hi = np.asarray(instance.mesh().bounds)
    q = rng.uniform(lo - pad, hi + pad, size=(n_query, 3))
    gt = instance.occupancy(q)
    R = random_rotation(rng)
    t = rng.uniform(-0.5, 0.5, size=3)
    f = torch.float32
    with torch.no_grad():
        enc = model.encode(torch.tensor(cloud_obj @ R.T + t, dtype=f))
        pred = (model.occupancy_logits(enc, torch.tensor(q @ R.T + t, dtype=f))[0] > 0).numpy()
    union = np.logical_or(pred, gt).sum()
    return float(np.logical_and(pred, gt).sum() / max(union, 1))


def calibrate_iso_level(model: NDFModel, instances: list, seed: int = 0,
                        levels_m: np.ndarray | None = None) -> tuple[float, dict]:
    """The predicted-distance level (metres) that maximises mean IoU on ``instances`` (training shapes).

    Returns (best level, {level: mean IoU}). Held-out shapes are never used here.
    """
    levels = np.linspace(-0.002, 0.006, 9) if levels_m is None else np.asarray(levels_m)
    rng = np.random.default_rng(seed)
    clouds = []
    for inst in instances:
        surface = np.asarray(inst.mesh().sample(4096, seed=int(rng.integers(2**31))))
        clouds.append(surface[rng.choice(len(surface), 1024, replace=False)])
    original = model.cfg
    scores = {}
    try:
        for level in levels:
            model.cfg = dataclasses.replace(original, iso_level_m=float(level))
            r = np.random.default_rng(seed)  # same poses and queries for every level
            scores[float(level)] = float(np.mean([occupancy_iou(model, i, c, r, n_query=20000)
                                                  for i, c in zip(instances, clouds, strict=True)]))
    finally:
        model.cfg = original
    best = max(scores, key=scores.get)
    return best, scores


def occupancy_iou_report(model: NDFModel, category: str, seed: int = 0, n_points: int = 1024) -> dict:
    """Mean IoU over the category's held-out instances: ``{"iou_full", "iou_partial", "per_instance"}``."""
    rng = np.random.default_rng(seed)
    full, partial, names = [], [], []
    for inst in get_family(category).test_instances():
        surface = np.asarray(inst.mesh().sample(8192, seed=int(rng.integers(2**31))))
        cloud = surface[rng.choice(len(surface), n_points, replace=False)]
        full.append(occupancy_iou(model, inst, cloud, rng))
        view = partial_view(surface, rng, n_cameras=2)
        cloud = view[rng.choice(len(view), n_points, replace=len(view) < n_points)]
        partial.append(occupancy_iou(model, inst, cloud, rng))
        names.append(inst.name)
    return {
        "iou_full": float(np.mean(full)),
        "iou_partial": float(np.mean(partial)),
        "per_instance": {n: {"full": a, "partial": b} for n, a, b in zip(names, full, partial, strict=True)},
    }
