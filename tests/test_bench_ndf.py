"""``nodtamp bench ndf``: the transfer and speed pieces, the ground-truth placements, the table."""

from __future__ import annotations

import numpy as np

from nodtamp.bench.ndf import (
    approach_trajectory,
    frame_in_stand,
    placement_transfer,
    skill_speed,
    trajectory_speed,
)
from nodtamp.bench.ndf_table import format_table
from nodtamp.geometry import invert_pose
from nodtamp.shapes.toolhang import demo_toolhang, toolhang_set
from nodtamp.skills import AdaptSettings, Corrections


def test_benchmark_pieces_run_and_score(small_model):
    """The bench's transfer and speed pieces run end to end (tiny model, few iterations)."""
    rng = np.random.default_rng(0)
    d = demo_toolhang()
    tests = [toolhang_set(i, split="test") for i in range(2)]
    out = placement_transfer(small_model, (d[1], d[0]), [(s[1], s[0]) for s in tests], frame_in_stand,
                             rng, n_starts=4, iters=4, label="frame_in_stand", progress=False, free_axis=2)
    assert set(out) >= {"median_mm", "max_mm", "median_deg", "max_deg"} and len(out["per_trial_mm"]) == 2
    # Modulo the free peg axis an angle error can only shrink: the full angle bounds it from above.
    assert all(a <= f + 1e-6 for a, f in zip(out["per_trial_deg"], out["per_trial_full_deg"], strict=True))
    # The part of the position error across the axis is at most all of it.
    assert all(r <= m + 0.01 for r, m in zip(out["per_trial_radial_mm"], out["per_trial_mm"], strict=True))
    up = placement_transfer(small_model, (d[1], d[0]), [(s[1], s[0]) for s in tests], frame_in_stand,
                            rng, n_starts=4, iters=4, label="frame_in_stand", progress=False, upright=True,
                            free_axis=2)
    # Upright stands and a yaw-only search: the peg axis keeps the demo's (vertical) tilt whatever the field.
    assert len(up["per_trial_mm"]) == 2 and up["max_deg"] < 1.0
    speed = trajectory_speed(small_model, rng, n_poses=3, n_starts=4, iters=4, refine_iters=2, repeats=2)
    assert speed["batched_s"] > 0 and speed["sequential_s"] > 0 and speed["ratio"] > 0 and speed["repeats"] == 2
    assert speed["batched_vs_sequential"] == speed["ratio"]


def test_skill_speed_times_every_skill_of_a_demo_chain():
    fast = AdaptSettings(n_starts=2, iters=4, refine_iters=1, corrections=Corrections.off())
    out = skill_speed(("mug_rim_bin",), repeats=1, settings=fast)
    assert set(out["per_skill"]) == {"mug_rim_pick", "mug_bin_place"}
    assert all(v["seconds"] > 0 and v["cpu_seconds"] > 0 for v in out["per_skill"].values())
    assert out["max"] >= out["median"] > 0 and out["n_starts"] == 2 and out["repeats"] == 1
    speed = {k: 1.0 for k in ("batched_s", "batched_err_mm", "sequential_s", "sequential_err_mm", "ratio",
                              "adapt_only_ratio", "sequential_gn_s", "sequential_gn_err_mm",
                              "batched_gn_localize_s", "batched_gn_localize_err_mm")}
    budget = {**speed, "ratio": 16.5, "n_starts": 8, "iters": 80}
    text = format_table({"iou_full": 0.5, "iou_partial": 0.4, "invariance_error": 1e-6, "transfer": {},
                         "speed": {**speed, "s_per_skill": out, "at_solve_budget": budget}})
    assert "seconds per skill" in text and "mug_bin_place" in text
    assert "at solve's budget (8 starts, 80 iterations)" in text and "ratio 16.5x" in text


def test_approach_trajectory_ends_on_the_grasp_and_backs_off_along_its_axis():
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    traj = approach_trajectory(T, n=5, back_off=0.1)
    assert traj.shape == (5, 4, 4) and np.allclose(traj[-1], T)
    assert np.allclose(traj[0][:3, 3], T[:3, 3] - 0.1 * T[:3, 2])


def test_frame_in_stand_puts_the_peg_tip_down_the_hole():
    stand, frame, _ = demo_toolhang()
    T_stand_frame = frame_in_stand(frame, stand, depth=0.03)
    tip = T_stand_frame @ frame.frame("peg_tip")
    hole = stand.frame("hole")
    assert np.allclose((invert_pose(hole) @ tip)[:3, 3], (0.0, 0.0, 0.03), atol=1e-9)
