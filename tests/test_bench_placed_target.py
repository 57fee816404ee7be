"""The placed-target benchmark: a real frame insertion in PyBullet, the fit against the simulator's truth."""

from __future__ import annotations

import pytest

from nodtamp.bench.placed_target import measure_placed_target


@pytest.mark.slow  # a four-skill ToolHang solve and three executed skills: ~30 s here
def test_a_placed_frame_is_measured_against_the_truth():
    r = measure_placed_target(200)
    assert r["status"] == "SOLVED" and r["step"] == "hang tool frame", r
    assert set(r) == {"seed", "status", "step", "before_median_mm", "after_median_mm", "whole_after_median_mm",
                      "believed", "whole_believed", "fit_shift_median_mm"}
    # The frame settles a few degrees off in its stand; the co-visible fit takes most of that back.
    assert r["believed"] and r["after_median_mm"] < r["before_median_mm"], r
