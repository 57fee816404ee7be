"""NDF diagnostics (nodtamp.bench.ndf_diagnostics): latent spectrum, frame equivariance and spread, bad inputs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from nodtamp.bench.ndf_diagnostics import (
    canonical_frame,
    frame_spread_deg,
    latent_spectrum,
    resample_iou,
    rotation_angle_deg,
    run_diagnostics,
    single_shape_fit,
)
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import random_rotation
from nodtamp.shapes import get_family


@pytest.fixture(scope="module")
def mug_surface() -> np.ndarray:
    return np.asarray(get_family("mug").demo_instance().mesh().sample(4096, seed=3))


def test_rotation_angle_of_known_rotations():
    c, s = np.cos(0.5), np.sin(0.5)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert rotation_angle_deg(np.eye(3), R) == pytest.approx(np.degrees(0.5), abs=1e-6)
    assert rotation_angle_deg(R, R) == pytest.approx(0.0, abs=1e-5)


def test_latent_spectrum_is_sorted_and_normalised(small_model, mug_surface):
    sp = latent_spectrum(small_model, mug_surface[:512])
    assert sp.shape == (3,)
    assert sp[0] == pytest.approx(1.0)
    assert np.all(np.diff(sp) <= 1e-9) and sp[-1] >= 0


def test_frame_rotates_with_the_cloud(small_model, mug_surface):
    cloud = mug_surface[:512]
    R = random_rotation(np.random.default_rng(1))
    F = canonical_frame(small_model, cloud)
    F_rot = canonical_frame(small_model, cloud @ R.T + np.array([0.2, -0.1, 0.3]))
    assert np.allclose(F.T @ F, np.eye(3), atol=1e-4)
    assert rotation_angle_deg(R @ F, F_rot) < 0.5


def test_frame_spread_is_zero_for_the_same_points_and_positive_for_resamples(small_model, mug_surface):
    rng = np.random.default_rng(0)
    same = frame_spread_deg(small_model, mug_surface[:512], rng, resamples=3, n_points=512)
    # choice without replacement of all 512 points is a permutation: the encoder is permutation invariant
    assert max(same) < 0.5
    spread = frame_spread_deg(small_model, mug_surface, rng, resamples=4, n_points=256)
    assert len(spread) == 3 and max(spread) > 0.0


def test_bad_inputs_name_the_input(small_model, mug_surface):
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInputError, match="surface"):
        frame_spread_deg(small_model, mug_surface[:100], rng, n_points=512)
    with pytest.raises(InvalidInputError, match="resamples"):
        frame_spread_deg(small_model, mug_surface, rng, resamples=1)


def test_report_on_shipped_weights_has_every_figure():
    out = run_diagnostics(["mug"], instances=1)
    d = out["mug"]
    assert len(d["latent_spectrum"]) == 3 and d["latent_spectrum"][0] == pytest.approx(1.0)
    for view in ("full", "partial"):
        assert 0.0 <= d["frame_spread_deg"][view]["median"] <= d["frame_spread_deg"][view]["max"] <= 180.0


def test_frame_spread_command_reads_a_weights_folder(tmp_path, small_model, capsys):
    """``frame-spread --weights FOLDER`` measures the folder's field, not the shipped one: a model written
    there with the pca frame reports its own spread (sign-free principal axes: small on full clouds)."""
    import json

    import torch

    from nodtamp.bench.ndf_diagnostics import main
    from nodtamp.ndf import load_model

    pca = load_model("cabinet")  # a trained pca-frame field, stored as a tool field
    torch.save({"category": "tool", "config": pca.cfg.to_dict(), "state_dict": pca.state_dict()}, tmp_path / "tool.pt")
    main(["frame-spread", "--category", "tool", "--weights", str(tmp_path)])
    d = json.loads(capsys.readouterr().out)["tool"]
    # (the shipped tool field's latent frame turns a median 84 deg between resamples)
    assert d["frame_spread_deg"]["full"]["median"] < 20.0


def test_resample_iou_and_single_shape_fit_run(small_model):
    inst = get_family("mug").train_instances()[1]
    ious = resample_iou(small_model, inst, resamples=2, n_points=256)
    assert len(ious) == 2 and all(0.0 <= x <= 1.0 for x in ious)
    fit = single_shape_fit("mug", index=1, steps=2, poses=2, hidden=16, latent_channels=8, encoder_channels=8)
    assert fit["instance"] == inst.name and fit["steps"] == 2 and len(fit["iou"]) == 2
    assert 0.0 <= fit["iou_mean"] <= 1.0
    with pytest.raises(InvalidInputError, match="index"):
        single_shape_fit("mug", index=999, steps=1)


def test_runs_as_a_module():
    for cmd in ("resample-iou", "fit-one"):
        out = subprocess.run([sys.executable, "-m", "nodtamp.bench.ndf_diagnostics", cmd, "--help"],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "--category" in out.stdout, out.stderr


def test_descriptor_noise_reports_every_figure_on_the_shipped_mug():
    from nodtamp.bench.ndf_diagnostics import descriptor_noise
    from nodtamp.ndf import load_model

    fig = descriptor_noise(load_model("mug"), samples=2, n_points=400, subsets=2, subset_points=200)
    assert len(fig["resample"]) == 1 and len(fig["moves"]) == 3 and len(fig["other_mugs"]) == 9
    assert all(0 < x < 2 for key in ("resample", "moves", "other_mugs", "subset_mean") for x in fig[key])
    assert 0 < fig["latent_change"][0] and 0 <= fig["frame_turn_deg"][0] <= 180
    assert 0 < fig["centre_shift_2mm"] < 2


def test_search_or_field_scores_the_found_and_the_true_grasp():
    from nodtamp.bench.ndf_diagnostics import search_or_field

    (row,) = search_or_field(range(1), budgets=((2, 5),))
    assert row["seed"] == 0 and 0 < row["truth_loss"] < 2
    assert set(row["2x5"]) == {"loss", "mm", "deg"} and 0 < row["2x5"]["loss"] < 2


def test_perceived_vs_full_scores_the_true_grasp_from_each_cloud():
    from nodtamp.bench.ndf_diagnostics import perceived_vs_full

    out = perceived_vs_full(range(1))
    assert set(out) == {"truth", "demo_vs_full", "perceived_vs_full", "median_truth", "median_demo_vs_full",
                        "median_perceived_vs_full"}
    assert all(len(out[k]) == 1 and 0.0 <= out[k][0] <= 2.0 for k in ("truth", "demo_vs_full", "perceived_vs_full"))


def test_flipped_reading_reads_the_cloud_either_way_up():
    from nodtamp.bench.ndf_diagnostics import flipped_reading
    from nodtamp.ndf.descriptor import encode_cache_info
    from nodtamp.ndf.weights import load_model

    (row,) = flipped_reading(range(1), budget=(2, 5))
    assert row["seed"] == 0 and row["mug"].startswith("mug_test_")
    settled, turned = row["settled"], row["turned"]
    assert 0 < settled["loss"] < 2 and 0 < turned["loss"] < 2
    assert (settled["mm"], settled["deg"]) != (turned["mm"], turned["deg"])  # the turn reached the field
    assert encode_cache_info(load_model("mug"))["entries"] == 0  # no turned encoding is left for a later caller
