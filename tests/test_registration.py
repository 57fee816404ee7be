"""Point-cloud registration: paired rigid fits, local ICP with a translation search, coarse search."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import make_pose, transform_points
from nodtamp.perception.registration import (
    _best_translation,
    chamfer_distance,
    coarse_register,
    register_clouds,
    register_local,
    rigid_fit,
)


def _yaw_pose(yaw_deg: float, t) -> np.ndarray:
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return make_pose(R, t)


def test_rigid_fit_recovers_a_yaw_and_rejects_unknown_families():
    rng = np.random.default_rng(0)
    A = rng.uniform(-0.1, 0.1, (50, 3))
    T = _yaw_pose(17.0, [0.01, -0.02, 0.005])
    B = transform_points(T, A)
    for dof in ("xyz_yaw", "se3"):
        np.testing.assert_allclose(rigid_fit(A, B, dof), T, atol=1e-9)
    with pytest.raises(UnknownNameError, match="xyz_yaw"):
        rigid_fit(A, B, "affine")


def _peg(length: float, radius: float = 0.007, n: int = 1500, seed: int = 0) -> np.ndarray:
    """Points on the upper half of a peg lying along +x from x = 0 to ``length`` (what a camera above
    sees), its end cap included."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, length, n)
    phi = rng.uniform(0.0, np.pi, n)
    side = np.column_stack([x, radius * np.cos(phi), radius * np.sin(phi)])
    r, a = radius * np.sqrt(rng.uniform(0, 1, 200)), rng.uniform(0.0, np.pi, 200)
    cap = np.column_stack([np.full(200, length), r * np.cos(a), r * np.abs(np.sin(a))])
    return np.concatenate([side, cap])


def test_register_local_slides_a_peg_end_onto_a_longer_pegs_end():
    """The demo's tip region of a 21 cm peg, placed 15 mm short of a 23.5 cm peg's tip and turned 5 deg,
    is registered so that its tip lands on the longer peg's tip (with and without the translation search)."""
    demo, new = _peg(0.21), _peg(0.235, seed=1)
    region_centre = np.array([0.17, 0.0, 0.0])
    T_off = _yaw_pose(5.0, [0.235 - 0.21 - 0.015, 0.002, 0.0])  # tip at 0.22: 15 mm short
    src = transform_points(T_off, demo)
    centre = T_off[:3, :3] @ region_centre + T_off[:3, 3]
    tip_demo = np.array([0.21, 0.0, 0.0])
    fit = register_local(src, new, centre, 0.07)
    assert fit is not None
    tip = transform_points(fit[0] @ T_off, tip_demo[None])[0]
    assert np.linalg.norm(tip - [0.235, 0.0, 0.0]) < 0.003, tip
    no_grid = register_local(src, new, centre, 0.07, grid_m=0.0)
    tip_icp = transform_points(no_grid[0] @ T_off, tip_demo[None])[0]
    assert np.linalg.norm(tip_icp - [0.235, 0.0, 0.0]) < 0.003, tip_icp
    # Nothing of the target near the region: no answer rather than a guess.
    assert register_local(src, new + [1.0, 0.0, 0.0], centre, 0.07) is None


def _standing_frame(seed: int, half: bool) -> np.ndarray:
    """An L of thin cylinders: a vertical peg 20 cm and a horizontal arm 10 cm along +x at its top; with
    ``half`` only the side facing -y (what one camera sees), else all round."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-np.pi, 0.0, 2000) if half else rng.uniform(-np.pi, np.pi, 2000)
    z = rng.uniform(0.0, 0.2, 1400)
    peg = np.c_[0.007 * np.cos(phi[:1400]), 0.007 * np.sin(phi[:1400]), z]
    x = rng.uniform(0.0, 0.1, 600)
    p2 = phi[1400:]
    arm = np.c_[x, 0.0055 * np.sin(p2), 0.2 + 0.0055 * np.cos(p2)]
    return np.concatenate([peg, arm])


def test_coarse_register_finds_the_basin_of_a_thin_part_seen_from_one_side():
    """A full L-shaped frame registered onto a half-seen copy (new samples) turned 130 deg and shifted
    3 cm: the coarse search's best start lies within a turn step of the truth, and local ICP from there
    puts the arm's tip within 6 mm."""
    full = _standing_frame(0, half=False)
    T_true = _yaw_pose(130.0, [0.6, -0.1, 0.03])
    seen = transform_points(T_true, _standing_frame(1, half=True))
    starts = coarse_register(full, seen)
    assert len(starts) == 3 and starts[0][0] <= starts[1][0] <= starts[2][0]
    cost, T = starts[0]
    turn = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    assert abs((turn - 130.0 + 180.0) % 360.0 - 180.0) <= 15.0
    fit = register_local(transform_points(T, full), seen, T[:3, 3] + T[:3, :3] @ full.mean(0), 0.3)
    assert fit is not None
    T_fit = fit[0] @ T
    tip = np.array([0.1, 0.0, 0.2])
    assert np.linalg.norm(transform_points(T_fit, tip[None])[0] - transform_points(T_true, tip[None])[0]) < 0.006
    with pytest.raises(InvalidInputError):
        coarse_register(full[:2], seen)


@pytest.mark.parametrize("seed", range(3))
def test_coarse_register_scores_every_shift_as_the_reference_does(seed):
    """Frames and pegs, turned and shifted at random, other samples, other grids: the lattice scoring gives
    the reference's starts (one tree query per shift), poses and costs equal to rounding."""
    rng = np.random.default_rng(seed)
    src = _standing_frame(seed, half=False) if seed != 1 else _peg(0.2, seed=seed)
    tgt = transform_points(_yaw_pose(rng.uniform(0, 360), rng.uniform(-0.05, 0.05, 3)),
                           _standing_frame(seed + 5, half=True) if seed != 1 else _peg(0.2, seed=seed + 5))
    kw = {} if seed == 0 else {"span_m": 0.03, "step_m": 0.01, "tau_m": 0.01, "turns_deg": range(0, 360, 30)}
    fast, ref = coarse_register(src, tgt, **kw), coarse_register(src, tgt, reference=True, **kw)
    assert len(fast) == len(ref) == 3
    for (c, T), (c_ref, T_ref) in zip(fast, ref, strict=True):
        assert c == pytest.approx(c_ref, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(T, T_ref, rtol=0, atol=1e-12)


def test_register_clouds_recovers_a_yaw_and_chamfer_distance():
    """A yawed, shifted copy of the L-shaped frame (same samples) is registered back to within a
    millimetre (its reported distance is between two 600-point subsamples: a couple of millimetres);
    Chamfer distance is zero on identical sets and rejects empty ones."""
    full = _standing_frame(0, half=False)
    T_true = _yaw_pose(40.0, [0.02, -0.01, 0.0])
    T, d = register_clouds(full, transform_points(T_true, full))
    assert d < 0.003
    assert np.abs(transform_points(T, full) - transform_points(T_true, full)).max() < 0.001
    assert chamfer_distance(full, full) == 0.0
    with pytest.raises(InvalidInputError, match="chamfer_distance"):
        chamfer_distance(full[:0], full)


def _both_searches(src, tgt, centre, radius, span, **kw):
    """The fast translation search and the reference (one tree query per point and shift) on one input."""
    fast = _best_translation(src, tgt, np.asarray(centre, dtype=float), radius, span, **kw)
    ref = _best_translation(src, tgt, np.asarray(centre, dtype=float), radius, span, reference=True, **kw)
    return fast, ref


def test_translation_search_matches_the_reference_on_a_captured_frame_in_stand_input():
    """Inputs captured from a ToolHang solve (frame_stand_insert's local registration, development seed 0):
    the fast grid scoring picks the same shift and reports the same cost as the reference."""
    data = np.load(Path(__file__).parent / "data" / "registration_frame_stand_insert.npz")
    (shift, cost), (shift_ref, cost_ref) = _both_searches(
        data["source"], data["target"], data["centre"], float(data["radius"]), float(data["span_m"])
    )
    np.testing.assert_array_equal(shift, shift_ref)
    assert cost == pytest.approx(cost_ref, rel=1e-12, abs=0.0)
    assert np.abs(shift).max() > 0.005  # a real shift, not the trivial answer


@pytest.mark.parametrize("seed", range(6))
def test_translation_search_matches_the_reference_on_random_clouds(seed):
    """Random peg and frame clouds, offsets, radii, spans, grids and caps: the same shift and cost."""
    rng = np.random.default_rng(seed)
    shape = _peg(rng.uniform(0.15, 0.25), seed=seed) if seed % 2 else _standing_frame(seed, half=bool(seed % 3))
    T = _yaw_pose(rng.uniform(-8, 8), rng.uniform(-0.012, 0.012, 3))
    other = _peg(0.22, seed=seed + 10) if seed % 2 else _standing_frame(seed + 10, half=True)
    src = transform_points(T, shape)
    centre = shape[rng.integers(len(shape))] + rng.normal(0, 0.01, 3)
    radius = rng.uniform(0.04, 0.1)
    kw = {} if seed < 3 else {"tau_m": rng.uniform(0.003, 0.008), "steps_m": (0.004, 0.002, 0.0005)}
    (shift, cost), (shift_ref, cost_ref) = _both_searches(src, other, centre, radius, rng.uniform(0.01, 0.025), **kw)
    np.testing.assert_array_equal(shift, shift_ref)
    assert cost == pytest.approx(cost_ref, rel=1e-12, abs=0.0)


def test_translation_search_breaks_ties_like_the_reference():
    """A flat patch onto itself (every in-plane shift costs nearly the same, identical points at zero
    distance): the same shift as the reference, and register_local's pose with the grid search on."""
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(-0.05, 0.05, (800, 2)), np.zeros(800)]
    (shift, cost), (shift_ref, cost_ref) = _both_searches(plane, plane, [0.0, 0.0, 0.0], 0.04, 0.02)
    np.testing.assert_array_equal(shift, shift_ref)
    assert cost == pytest.approx(cost_ref, rel=1e-12, abs=0.0)
    grid = np.stack(np.meshgrid(*[np.arange(0.0, 0.05, 0.0025)] * 3, indexing="ij"), -1).reshape(-1, 3)
    (shift, cost), (shift_ref, cost_ref) = _both_searches(grid, grid + 0.001, grid.mean(0), 0.03, 0.02)
    np.testing.assert_array_equal(shift, shift_ref)
    assert cost == pytest.approx(cost_ref, rel=1e-12, abs=0.0)


def test_register_local_keeps_its_answers():
    """The same inputs twice: one computation, the same answer (a copy the caller may change); other
    inputs or settings are computed again."""
    from nodtamp.digest import clear_kept
    from nodtamp.perception import registration

    rng = np.random.default_rng(0)
    peg = _peg(0.2, seed=1)
    moved = transform_points(_yaw_pose(3.0, [0.004, -0.002, 0.0]), peg)
    centre = peg.mean(0)
    clear_kept()
    kept = registration._register_local.cache
    T1, cost1, n1 = register_local(moved, peg, centre, 0.08)
    T1[:] = 0.0
    T2, cost2, n2 = register_local(moved, peg, centre, 0.08)
    assert len(kept) == 1 and (cost1, n1) == (cost2, n2) and np.abs(T2[:3, :3]).sum() > 0
    clear_kept()
    np.testing.assert_array_equal(T2, register_local(moved, peg, centre, 0.08)[0])  # computed again: the same
    register_local(moved, peg, centre, 0.08, grid_m=0.0)
    register_local(moved + rng.normal(0, 1e-4, moved.shape), peg, centre, 0.08)
    assert len(kept) == 3


def _plain_icp(src, tgt, centre, radius, dof="xyz_yaw", iters=30, pair_m=(0.025, 0.006), min_pairs=20):
    """register_local's ICP written plainly (unbounded searches, every tree built afresh each step)."""
    from scipy.spatial import cKDTree

    src = src[np.linalg.norm(src - centre, axis=1) <= radius]
    tree_all, T = cKDTree(tgt), np.eye(4)
    for k in range(iters):
        gate = pair_m[0] + (pair_m[1] - pair_m[0]) * min(1.0, k / max(1, iters // 2))
        moved = src @ T[:3, :3].T + T[:3, 3]
        piece = tgt[tree_all.query_ball_point(T[:3, :3] @ centre + T[:3, 3], radius)]
        if len(piece) < min_pairs:
            return None
        d_st, j_st = cKDTree(piece).query(moved)
        d_ts, j_ts = cKDTree(moved).query(piece)
        keep_s, keep_t = d_st <= gate, d_ts <= gate
        if min(keep_s.sum(), keep_t.sum()) < min_pairs:
            return None
        A = np.concatenate([moved[keep_s], moved[j_ts[keep_t]]])
        B = np.concatenate([piece[j_st[keep_s]], piece[keep_t]])
        dT = rigid_fit(A, B, dof)
        T = dT @ T
        if k >= iters // 2 and np.abs(dT - np.eye(4)).max() < 1e-12:
            break
    return T


@pytest.mark.parametrize("seed", range(4))
def test_local_icp_pairs_as_a_plain_icp_does(seed):
    """The gated searches, the source's tree queried with the piece moved back, and a piece's tree kept while
    the ball cuts the same points change nothing: the pose of a plain ICP to round-off."""
    rng = np.random.default_rng(seed)
    shape = _peg(rng.uniform(0.15, 0.25), seed=seed) if seed % 2 else _standing_frame(seed, half=bool(seed % 3))
    other = _peg(0.22, seed=seed + 10) if seed % 2 else _standing_frame(seed + 10, half=True)
    src = transform_points(_yaw_pose(rng.uniform(-8, 8), rng.uniform(-0.012, 0.012, 3)), shape)
    centre = shape[rng.integers(len(shape))] + rng.normal(0, 0.01, 3)
    radius = rng.uniform(0.05, 0.1)
    dof = ("xyz_yaw", "se3")[seed % 2]
    fit = register_local(src, other, centre, radius, dof=dof, grid_m=0.0)
    ref = _plain_icp(src, other, centre, radius, dof)
    assert (fit is None) == (ref is None)
    if ref is not None:
        np.testing.assert_allclose(fit[0], ref, atol=1e-12)
