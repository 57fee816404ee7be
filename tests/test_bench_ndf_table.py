"""The text table of ``nodtamp bench ndf``."""

from __future__ import annotations

from nodtamp.bench.ndf_table import format_table


def test_format_table_says_when_a_category_has_no_weights():
    speed = {k: 1.0 for k in ("batched_s", "batched_err_mm", "sequential_s", "sequential_err_mm", "ratio",
                              "adapt_only_ratio", "sequential_gn_s", "sequential_gn_err_mm",
                              "batched_gn_localize_s", "batched_gn_localize_err_mm")}
    row = {"median_mm": 1.0, "max_mm": 2.0, "median_deg": 3.0, "max_deg": 4.0}
    text = format_table({"iou_full": 0.5, "iou_partial": 0.4, "invariance_error": 1e-6,
                         "transfer": {"handle": row, "frame_in_stand": None}, "speed": speed})
    assert "handle" in text and "no trained weights" in text and "20-pose trajectory" in text
