"""One ``nodtamp train-ndf`` run: train (or resume), calibrate the iso level, report IoU, export the weights."""

from __future__ import annotations

import json
from pathlib import Path

from nodtamp.errors import InvalidInputError

__all__ = ["DESIGNS", "DESIGN_LOCAL_CHANNELS", "train_ndf"]

# --design of train-ndf -> NDFConfig.local_channels (0: the global design).
DESIGN_LOCAL_CHANNELS = {"global": 0, "local": 32, "local-free": 32}
DESIGNS = tuple(DESIGN_LOCAL_CHANNELS)


def train_ndf(category: str, steps: int, *, seed: int = 0, run_dir: str | None = None, threads: int = 0,
              frame: str = "latent", export: bool = True, design: str = "global", device: str = "cpu",
              out_dir: str | None = None, init_from: str | None = None, consistency: float = 0.0,
              lr: float | None = None, lr_final: float | None = None, tabletop_views: float = 0.0,
              partial_fraction: float | None = None, frame_fit: str | None = None,
              train_instances: int | None = None) -> None:
    """Train the descriptor field of ``category`` (resuming from ``run_dir``), calibrate its iso level,
    report occupancy IoU and (``export``) write the weights with their provenance JSON (to ``out_dir``,
    default the shipped weights folder).

    ``init_from``: a weights file to start from (fine-tuning; its architecture is kept, ``design`` and
    ``frame`` are then unused); ``consistency``: the weight of the descriptor-consistency term
    (:class:`~nodtamp.ndf.training.TrainConfig`); ``lr`` / ``lr_final``: the step sizes' cosine schedule
    (default: TrainConfig's); ``tabletop_views`` / ``partial_fraction``: TrainConfig's fields of those names
    (which partial views the clouds are, and how many of the clouds); ``frame_fit``: the weights'
    ``NDFConfig.frame_fit`` (default: "none", or the ``init_from`` file's); ``train_instances``: how many shape
    instances to train on (default: the family's fixed training split, 24)."""
    import dataclasses

    import torch

    from nodtamp.ndf.inspect import calibrate_iso_level, occupancy_iou_report
    from nodtamp.ndf.model import NDFConfig
    from nodtamp.ndf.training import TrainConfig, train
    from nodtamp.ndf.weights import WEIGHTS_DIR, export_weights
    from nodtamp.shapes import get_family

    if threads:
        torch.set_num_threads(threads)
    if design not in DESIGN_LOCAL_CHANNELS:
        raise InvalidInputError("--design", design, f"one of {DESIGNS}")
    model_cfg = NDFConfig(frame=frame, local_channels=DESIGN_LOCAL_CHANNELS[design],
                          local_invariants="free" if design == "local-free" else "frame")
    if init_from:
        from nodtamp.ndf.weights import read_weights

        model_cfg = read_weights(Path(init_from), category).cfg
        design = "local-free" if model_cfg.local_invariants == "free" and model_cfg.local_channels else (
            "local" if model_cfg.local_channels else "global")
    if frame_fit is not None:
        model_cfg = dataclasses.replace(model_cfg, frame_fit=frame_fit)
    if not 0.0 <= tabletop_views <= 1.0:
        raise InvalidInputError("--tabletop-views", tabletop_views, "a fraction in [0, 1]")
    if partial_fraction is not None and not 0.0 <= partial_fraction <= 1.0:
        raise InvalidInputError("--partial-fraction", partial_fraction, "a fraction in [0, 1]")
    if train_instances is not None:
        n_fixed = get_family(category).n_train
        if int(train_instances) < n_fixed:
            raise InvalidInputError("--instances", train_instances,
                                    f"an integer >= {n_fixed} (the fixed training split)")
    given = (("lr", lr), ("lr_final", lr_final), ("partial_fraction", partial_fraction))
    optional = {k: float(v) for k, v in given if v is not None}
    cfg = TrainConfig(category=category, steps=steps, seed=seed, model=model_cfg, consistency_weight=float(consistency),
                      init_from=None if init_from is None else str(init_from), tabletop_views=float(tabletop_views),
                      train_instances=None if train_instances is None else int(train_instances), **optional)
    run_path = Path(run_dir or f"runs/ndf-{category}" + ("" if design == "global" else f"-{design}"))
    model = train(cfg, run_path, device=device)
    level, scores = calibrate_iso_level(model, get_family(category).train_instances()[:6])
    model.cfg = dataclasses.replace(model.cfg, iso_level_m=level)
    iou = occupancy_iou_report(model, category)
    print(json.dumps({"iso_level_m": level, "train_iou_by_level": scores, **iou}, indent=2))
    if export:
        path = export_weights(model, cfg, run_path, out_dir=Path(out_dir) if out_dir else WEIGHTS_DIR,
                              extra={"iou": iou, "iso_level_m": level, "train_iou_by_level": scores,
                                     "device": device, "design": design})
        print(f"wrote {path}")
