"""``nodtamp bench ndf-designs``: two or more descriptor-field designs side by side on one bench.

Each design is a folder of weights (``label=DIR``; a category missing there falls back to the shipped
file, so a folder may hold only the retrained mug). Every design sees the same random draws. Figures
per design (JSON ``designs.<label>``):

* ``iou_full`` / ``iou_partial``: occupancy IoU of the mug field on the held-out mugs (no target: thin
  walls make volumetric IoU a poor judge of a descriptor field);
* ``invariance_error``: max relative change of psi under a random SE(3) move of cloud and pose;
* ``sampling_noise``: the demo grasp's descriptor change between surface samples of one mug in one pose,
  against its change 1 cm / 30 deg away (:func:`sampling_noise`; ``ratio`` lower is better);
* ``transfer.handle`` / ``transfer.rim``: the demo mug's grasp frame transferred by ``ndf_optimize`` to
  each of the 9 held-out mugs from a full surface cloud (median / max mm and deg);
* ``transfer_ood.handle`` / ``transfer_ood.rim``: the same on the 9 out-of-range mugs
  (``MugFamily.ood_instances``: taller, wider, thicker or thinner handles and walls);
* ``perceived.handle`` / ``perceived.rim``: the demo's pick skill adapted by the paper's method (every
  correction off) from the MugPicking test scenes' own perceived partial clouds (4 cameras, 2000 points),
  final TCP error against the true grasp frame, and whether the executed pick lifted the mug;
  ``median_loss`` / ``median_truth_loss``: descriptor distances of the found grasp and of the true one,
  ``below_truth``: the trials whose found grasp scores below the true one (the field's error, not the
  search's);
* ``placement.mug_in_cabinet_upright`` / ``placement.mug_in_cabinet``: where the folder holds a cabinet
  field, the mug-in-cabinet placement transfer of ``bench ndf`` with it (:func:`cabinet_placement`);
* ``seconds``: wall time of that design's figures.

Ground truth only scores; the optimiser sees clouds alone.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from nodtamp.errors import InvalidInputError
from nodtamp.ndf.inspect import occupancy_iou_report
from nodtamp.ndf.weights import folder_provider
from nodtamp.shapes import get_family

__all__ = ["parse_design_args", "perceived_pick", "run_design_comparison", "sampling_noise"]


def parse_design_args(specs: list[str]) -> dict[str, Path]:
    """``["label=DIR", ...]`` -> {label: folder}; each folder must hold at least one ``<category>.pt``."""
    out: dict[str, Path] = {}
    for spec in specs:
        label, sep, folder = spec.partition("=")
        if not sep or not label or not folder:
            raise InvalidInputError("--weights", repr(spec), "LABEL=FOLDER (e.g. local=runs/weights-local)")
        folder_provider(folder)  # checks the folder holds weights
        out[label] = Path(folder)
    if len(out) < 2:
        raise InvalidInputError("--weights", f"{len(out)} design(s)", "at least two LABEL=FOLDER designs to compare")
    return out


def perceived_pick(provider, grasp: str, seeds: range) -> dict:
    """The demo's ``grasp`` ("handle" or "rim") pick adapted by the paper's method (every correction off,
    solve's optimiser budget) from the perceived clouds of the MugPicking test scenes ``seeds``, executed:
    median / max TCP error against the true grasp (mm, deg), how many lifted the mug, and the field-or-
    search figures (``below_truth``)."""
    from nodtamp.bench.skills import _pick
    from nodtamp.skills import AdaptSettings, Corrections
    from nodtamp.solve import FAST_ADAPT

    settings = AdaptSettings(n_starts=FAST_ADAPT.n_starts_se3 or FAST_ADAPT.n_starts,
                             iters=FAST_ADAPT.iters_se3 or FAST_ADAPT.iters,
                             corrections=Corrections.off())
    res = _pick(provider, settings, seeds, grasp=grasp)
    mm = np.array([t["end_error_mm"] for t in res["per_trial"]])
    deg = np.array([t["end_error_deg"] for t in res["per_trial"]])
    found = np.array([t["loss"] for t in res["per_trial"]])
    truth = np.array([t["truth_loss"] for t in res["per_trial"]])
    return {
        "median_mm": float(np.median(mm)), "max_mm": float(mm.max()),
        "median_deg": float(np.median(deg)), "max_deg": float(deg.max()),
        "lifted": res["lifted"], "trials": res["trials"],
        # Field or search: the found grasp's descriptor distance against the true grasp's; a wrong grasp that
        # scores below the truth is the field's error (more starts would not find the truth).
        "median_loss": float(np.median(found)), "median_truth_loss": float(np.median(truth)),
        "below_truth": int(np.sum(found < truth)),
        "per_trial_mm": [round(float(x), 2) for x in mm], "per_trial_deg": [round(float(x), 2) for x in deg],
    }


def sampling_noise(model, rng: np.random.Generator, samples: int = 5, n_points: int = 2000) -> dict:
    """How much the demo mug's handle-grasp descriptor moves between surface samples of the same mug in the
    same pose (``noise``: median over sample pairs), against how much it moves 1 cm along x, 1 cm along z
    and 30 deg about the approach axis away from the grasp on one sample (``separation``: median), and
    their ratio (lower is a sharper, steadier field). Descriptor distances of unit descriptors, 0-2."""
    from nodtamp.bench.metrics import surface_cloud
    from nodtamp.geometry import axis_angle_to_matrix, make_pose
    from nodtamp.ndf import descriptor, gripper_query_points

    qp = gripper_query_points()
    mug = get_family("mug").demo_instance()
    G = mug.frame("handle_grasp")
    clouds = [surface_cloud(mug, np.eye(4), n_points, rng) for _ in range(samples)]
    zs = [descriptor(model, P, G[None], qp).reshape(-1) for P in clouds]
    noise = [float(np.linalg.norm(zs[i] - zs[j])) for i in range(samples) for j in range(i + 1, samples)]
    moves = [make_pose(np.eye(3), [0.01, 0.0, 0.0]), make_pose(np.eye(3), [0.0, 0.0, 0.01]),
             make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(30.0)])), [0.0, 0.0, 0.0])]
    sep = [float(np.linalg.norm(zs[0] - descriptor(model, clouds[0], (G @ M)[None], qp).reshape(-1))) for M in moves]
    return {"noise": float(np.median(noise)), "separation": float(np.median(sep)),
            "ratio": float(np.median(noise) / max(np.median(sep), 1e-9))}


def cabinet_placement(provider, seed: int = 0, quick: bool = False, progress: bool = True) -> dict:
    """The mug-in-cabinet placement transfer of ``bench ndf`` with ``provider``'s cabinet field:
    ``mug_in_cabinet_upright`` (yaw-only search) and ``mug_in_cabinet`` (SE(3) search), the same draws for
    every provider (``seed``)."""
    from nodtamp.bench.ndf import mug_in_cabinet, placement_transfer
    from nodtamp.shapes.cabinet import Cabinet

    n_starts, iters = (8, 150) if quick else (16, 300)
    mugs = get_family("mug")
    demo_pair = (mugs.demo_instance(), Cabinet.for_mug(mugs.demo_instance()))
    pairs = [(m, Cabinet.for_mug(m)) for m in mugs.test_instances()]
    out = {}
    for key, upright in (("mug_in_cabinet_upright", True), ("mug_in_cabinet", False)):
        rng = np.random.default_rng([seed, 3])
        out[key] = placement_transfer(provider("cabinet"), demo_pair, pairs, mug_in_cabinet, rng, n_starts, iters,
                                      key, progress, upright=upright)
    return out


def run_design_comparison(designs: Mapping[str, Path], json_path: str | Path | None = None, seed: int = 0,
                          quick: bool = False, progress: bool = True) -> dict:
    """The figures of the module docstring for every design; prints a table, optionally writes JSON."""
    from nodtamp.bench.ndf import grasp_transfer, invariance_error

    n_starts, iters = (8, 150) if quick else (16, 300)
    seeds = range(3) if quick else range(9)
    figures: dict = {"quick": quick, "seed": seed, "threads": torch.get_num_threads(), "designs": {}}
    for label, folder in designs.items():
        t0 = time.time()
        provider = folder_provider(folder)
        mug = provider("mug")
        rng = np.random.default_rng(seed)  # the same draws for every design
        iou = occupancy_iou_report(mug, "mug", seed=seed)
        f = {
            "folder": str(folder),
            "design": mug.cfg.design,
            "iou_full": iou["iou_full"],
            "iou_partial": iou["iou_partial"],
            "invariance_error": invariance_error(mug, rng, trials=3 if quick else 10),
            "sampling_noise": sampling_noise(mug, np.random.default_rng([seed, 4]), samples=3 if quick else 5),
            "transfer": {name: grasp_transfer(mug, frame, rng, n_starts, iters, progress)
                         for name, frame in (("handle", "handle_grasp"), ("rim", "rim_grasp"))},
            "transfer_ood": {name: grasp_transfer(mug, frame, np.random.default_rng([seed, 2]), n_starts, iters,
                                                  progress, get_family("mug").ood_instances())
                             for name, frame in (("handle", "handle_grasp"), ("rim", "rim_grasp"))},
            "perceived": {g: perceived_pick(provider, g, seeds) for g in ("handle", "rim")},
        }
        if (Path(folder) / "cabinet.pt").exists():
            f["placement"] = cabinet_placement(provider, seed, quick, progress)
        f["seconds"] = time.time() - t0
        figures["designs"][label] = f
        if json_path:  # written as each design finishes
            Path(json_path).parent.mkdir(parents=True, exist_ok=True)
            Path(json_path).write_text(json.dumps(figures, indent=2) + "\n")
    print(format_design_table(figures))
    return figures


def format_design_table(figures: dict) -> str:
    rows = ["| design | IoU full / partial | sampling noise / separation | transfer handle mm / deg | "
            "transfer rim mm / deg | "
            "OOD handle mm / deg | OOD rim mm / deg | "
            "perceived handle mm / deg, lifted, below truth | perceived rim mm / deg, lifted, below truth |",
            "|---" * 9 + "|"]
    for label, f in figures["designs"].items():
        t, p = f["transfer"], f["perceived"]
        noise = f.get("sampling_noise")
        cells = [f"{label} ({f['design']})", f"{f['iou_full']:.2f} / {f['iou_partial']:.2f}",
                 f"{noise['noise']:.2f} / {noise['separation']:.2f}" if noise else "-"]
        cells += [f"{t[g]['median_mm']:.1f} / {t[g]['median_deg']:.1f}" for g in ("handle", "rim")]
        cells += [f"{f['transfer_ood'][g]['median_mm']:.1f} / {f['transfer_ood'][g]['median_deg']:.1f}"
                  for g in ("handle", "rim")]
        cells += [f"{p[g]['median_mm']:.1f} / {p[g]['median_deg']:.1f}, {p[g]['lifted']}/{p[g]['trials']}"
                  + (f", {p[g]['below_truth']}/{p[g]['trials']}" if "below_truth" in p[g] else "")
                  for g in ("handle", "rim")]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)
