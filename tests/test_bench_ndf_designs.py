"""``bench ndf-designs``: its design arguments and its table (the figures themselves are a bench run)."""

from __future__ import annotations

import shutil

import pytest

from nodtamp.bench.ndf_designs import format_design_table, parse_design_args
from nodtamp.errors import InvalidInputError
from nodtamp.ndf.weights import WEIGHTS_DIR


def test_designs_are_label_folder_pairs_holding_weights(tmp_path):
    with pytest.raises(InvalidInputError, match="LABEL=FOLDER"):
        parse_design_args(["global", "local=x"])
    with pytest.raises(InvalidInputError, match="weight files"):
        parse_design_args([f"global={WEIGHTS_DIR}", f"local={tmp_path}"])
    shutil.copy(WEIGHTS_DIR / "mug.pt", tmp_path / "mug.pt")
    with pytest.raises(InvalidInputError, match="at least two"):
        parse_design_args([f"local={tmp_path}"])
    designs = parse_design_args([f"global={WEIGHTS_DIR}", f"local={tmp_path}"])
    assert list(designs) == ["global", "local"] and designs["local"] == tmp_path


def test_table_has_one_row_per_design():
    cell = {"median_mm": 1.0, "median_deg": 2.0, "max_mm": 3.0, "max_deg": 4.0}
    picks = {**cell, "lifted": 5, "trials": 9}
    row = {"design": "global", "iou_full": 0.3, "iou_partial": 0.2, "transfer": {"handle": cell, "rim": cell},
           "transfer_ood": {"handle": cell, "rim": cell}, "perceived": {"handle": picks, "rim": picks}}
    text = format_design_table({"designs": {"a": row, "b": {**row, "design": "local"}}})
    lines = text.splitlines()
    assert len(lines) == 4 and "b (local)" in lines[3] and "5/9" in lines[2]
    # Figures written before the field-or-search count was added still print.
    picks["below_truth"] = 7
    assert "5/9, 7/9" in format_design_table({"designs": {"a": row}}).splitlines()[2]


def test_sampling_noise_compares_resamples_with_moves_of_the_grasp():
    import numpy as np

    from nodtamp.bench.ndf_designs import sampling_noise
    from nodtamp.ndf import load_model

    fig = sampling_noise(load_model("mug"), np.random.default_rng(0), samples=3, n_points=500)
    assert set(fig) == {"noise", "separation", "ratio"}
    assert 0 < fig["noise"] < 2 and 0 < fig["separation"] < 2
    assert fig["ratio"] == fig["noise"] / fig["separation"]
