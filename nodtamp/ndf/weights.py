"""Trained NDF weights on disk: the shipped files, loading them for the planner, exporting new ones.

A weights file ``<category>.pt`` holds plain containers and tensors only (``{"category", "config",
"state_dict"}``; files written before the category was stored hold the last two), and is read with
``torch.load(weights_only=True)``, so loading a file runs no code from it. ``<category>.json`` beside it
says how it was made (training config, steps, time, IoU, command).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.ndf.model import NDFConfig, NDFModel

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(NDFConfig))
# Training checkpoints written before the learning rate was stored as a Python float hold it as a numpy
# float64: the only objects besides tensors and plain containers a checkpoint may hold, allowed by name.
_NUMPY_FLOAT_GLOBALS = [np.float64(0.0).__reduce__()[0], np.dtype, type(np.dtype(np.float64))]


def load_checkpoint(path: Path) -> dict:
    """A training run's ``checkpoint.pt`` (model, optimiser, step, random states), read weights-only."""
    with torch.serialization.safe_globals(_NUMPY_FLOAT_GLOBALS):
        return torch.load(path, weights_only=True)


def export_weights(model: NDFModel, cfg: Any, run_dir: Path, out_dir: Path = WEIGHTS_DIR,
                   extra: dict | None = None) -> Path:
    """Write ``<category>.pt`` (category, architecture, state dict) and ``<category>.json`` (how it was made).

    cfg: the run's ``nodtamp.ndf.training.TrainConfig``; run_dir: its folder (``checkpoint.pt``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{cfg.category}.pt"
    torch.save({"category": cfg.category, "config": model.cfg.to_dict(), "state_dict": model.state_dict()}, path)
    ckpt = load_checkpoint(Path(run_dir) / "checkpoint.pt")
    meta = {
        "category": cfg.category,
        "train_config": cfg.to_dict(),
        "steps": ckpt["step"],
        "train_time_s": round(ckpt["elapsed_s"], 1),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "command": _command(cfg),
    }
    meta.update(extra or {})
    (out_dir / f"{cfg.category}.json").write_text(json.dumps(meta, indent=2) + "\n")
    return path


def _command(cfg: Any) -> str:
    """The ``nodtamp train-ndf`` command line that makes ``cfg`` (a TrainConfig)."""
    cmd = f"nodtamp train-ndf --category {cfg.category} --steps {cfg.steps}"
    if getattr(cfg, "init_from", None):
        cmd += f" --init-from {cfg.init_from}"
    else:
        cmd += f" --frame {cfg.model.frame}" if cfg.model.frame != "latent" else ""
        cmd += f" --design {cfg.model.design}" if cfg.model.design != "global" else ""
    if getattr(cfg.model, "frame_fit", "none") != "none":
        cmd += f" --frame-fit {cfg.model.frame_fit}"
    if getattr(cfg, "consistency_weight", 0.0):
        cmd += f" --consistency {cfg.consistency_weight:g}"
    for flag, name, default in (("--lr", "lr", 1e-3), ("--lr-final", "lr_final", 1e-4),
                                ("--tabletop-views", "tabletop_views", 0.0),
                                ("--partial-fraction", "partial_fraction", 0.5)):
        if getattr(cfg, name, default) != default:
            cmd += f" {flag} {getattr(cfg, name):g}"
    if getattr(cfg, "train_instances", None) is not None:
        cmd += f" --instances {cfg.train_instances}"
    return cmd


_MODEL_CACHE: dict[tuple[str, str], NDFModel] = {}


def available_categories(weights_dir: Path = WEIGHTS_DIR) -> list[str]:
    return sorted(p.stem for p in Path(weights_dir).glob("*.pt"))


def _bad_weights(path: Path, category: str, got: str, expected: str) -> InvalidInputError:
    return InvalidInputError(f"NDF weights file {path} (category {category!r})", got, expected)


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _recorded_category(path: Path, blob: dict) -> str | None:
    """The category the file says it was trained for: its own ``category`` entry, else its JSON's."""
    if "category" in blob:
        return str(blob["category"])
    meta = path.with_suffix(".json")
    if meta.exists():
        try:
            return json.loads(meta.read_text()).get("category")
        except (json.JSONDecodeError, AttributeError):
            return None
    return None


def read_weights(path: Path, category: str) -> NDFModel:
    """The model stored in ``path`` for ``category`` (eval mode), after checking the file is one.

    Raises InvalidInputError naming the file, the category and what was expected when the file cannot be
    read without running code from it, was trained for another category, or holds a config or a state
    dict this architecture does not have (an older or newer format).
    """
    path = Path(path)
    expected = (f"a file written by nodtamp.ndf.weights.export_weights for {category!r} "
                f"(nodtamp train-ndf --category {category})")
    try:
        blob = torch.load(path, weights_only=True)
    except Exception as exc:  # an unpickling error, a truncated or foreign file: all say the same to a user
        got = f"a file torch cannot load as plain tensors ({_one_line(exc)})"
        raise _bad_weights(path, category, got, expected) from exc
    if not isinstance(blob, dict) or not {"config", "state_dict"} <= set(blob):
        keys = sorted(map(str, blob)) if isinstance(blob, dict) else type(blob).__name__
        raise _bad_weights(path, category, f"entries {keys}", "a dict with 'config' and 'state_dict'; " + expected)
    recorded = _recorded_category(path, blob)
    if recorded is not None and recorded != category:
        raise _bad_weights(path, category, f"weights trained for category {recorded!r}", expected)
    config = blob["config"]
    if not isinstance(config, dict):
        raise _bad_weights(path, category, f"a config of type {type(config).__name__}",
                           f"a dict of NDFConfig fields {list(_CONFIG_FIELDS)}")
    unknown = sorted(set(config) - set(_CONFIG_FIELDS))
    if unknown:
        raise _bad_weights(path, category, f"config fields {unknown} this NDFConfig does not have",
                           f"only NDFConfig fields {list(_CONFIG_FIELDS)}; " + expected)
    try:
        model = NDFModel(NDFConfig(**config))
        model.load_state_dict(blob["state_dict"])
    except (RuntimeError, TypeError, ValueError) as exc:
        got = f"a config and state dict that do not fit this architecture ({_one_line(exc)})"
        raise _bad_weights(path, category, got, expected) from exc
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def folder_provider(folder: str | Path):
    """A model provider (category -> NDFModel) that loads ``folder/<category>.pt`` where that file exists
    and the shipped weights otherwise; InvalidInputError when ``folder`` holds no weight file."""
    folder = Path(folder)
    if not folder.is_dir() or not any(folder.glob("*.pt")):
        raise InvalidInputError("NDF weights folder", str(folder), "a folder holding <category>.pt weight files")

    def provide(category: str) -> NDFModel:
        own = folder / f"{category}.pt"
        return load_model(category, weights_dir=folder if own.exists() else WEIGHTS_DIR)

    return provide


def load_model(category: str, weights_dir: Path = WEIGHTS_DIR) -> NDFModel:
    """The shipped (or given) trained NDF for a category, in eval mode; cached per process."""
    path = Path(weights_dir) / f"{category}.pt"
    key = (category, str(path))
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    if not path.exists():
        raise UnknownNameError("NDF category", category, available_categories(weights_dir))
    model = read_weights(path, category)
    _MODEL_CACHE[key] = model
    return model
