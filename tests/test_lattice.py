"""The lattice nearest-partner search against one tree query per point and shift."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nodtamp.perception.lattice import lattice_nearest_sq


def _by_tree(points, partners, axes, tau):
    """The reference: one query per shifted point; the distance where below tau, inf elsewhere."""
    X, Y, Z = axes
    out = np.full((len(X), len(Y), len(Z), len(points)), np.inf)
    tree = cKDTree(partners)
    for a, x in enumerate(X):
        for b, y in enumerate(Y):
            for c, z in enumerate(Z):
                d, _ = tree.query(points + np.array([x, y, z]), distance_upper_bound=tau)
                ok = d < tau
                out[a, b, c, ok] = d[ok]
    return out


@pytest.mark.parametrize("seed", range(4))
def test_lattice_matches_one_tree_query_per_shift(seed):
    """Random clouds, grids of 1-9 nodes a side (offset, uneven spans), caps of 2-8 mm: the square roots of
    the squared distances are the tree's distances bit for bit wherever one lies below the cap, inf
    everywhere else."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.03, 0.03, (rng.integers(20, 80), 3))
    partners = points[rng.choice(len(points), len(points) // 2)] + rng.normal(0, 0.004, (len(points) // 2, 3))
    partners = np.vstack([partners, rng.uniform(-0.05, 0.05, (30, 3))])
    axes = tuple(rng.uniform(-0.01, 0.01) + np.arange(n) * rng.uniform(0.0005, 0.005)
                 for n in rng.integers(1, 10, 3))
    tau = float(rng.uniform(0.002, 0.008))
    got = lattice_nearest_sq(points, partners, axes, tau)
    ref = _by_tree(points, partners, axes, tau)
    assert got.shape == ref.shape
    np.testing.assert_array_equal(np.sqrt(got), ref)
    assert np.isfinite(got).any() and np.isinf(got).any()  # both cases met


def test_lattice_with_nothing_in_reach_or_no_points():
    """Partners far away give inf everywhere; empty inputs give an array of the right shape."""
    axes = (np.linspace(-0.002, 0.002, 3),) * 3
    far = lattice_nearest_sq(np.zeros((4, 3)), np.full((5, 3), 1.0), axes, 0.005)
    assert far.shape == (3, 3, 3, 4) and np.isinf(far).all()
    assert lattice_nearest_sq(np.zeros((0, 3)), np.ones((5, 3)), axes, 0.005).shape == (3, 3, 3, 0)
    assert np.isinf(lattice_nearest_sq(np.zeros((2, 3)), np.zeros((0, 3)), axes, 0.005)).all()
