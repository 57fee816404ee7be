"""Nearest partners over a lattice of shifts: for every point and every shift of an evenly spaced grid,
the squared distance to the nearest partner point within a cap (the inner loop of the translation search
in :mod:`nodtamp.perception.registration`).

The numbers are bit for bit those of ``cKDTree(partners).query(point + shift)``: the shifted point
rounded first, minus the partner, the squares summed x, y, then z. What changes is the work: each
point's partners within reach are listed once by one tree query, and a compiled loop (numba) visits, for
each (point, partner) pair, only the shifts of the grid that could lie within the cap of it.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["lattice_nearest_sq"]

_EPS_M = 1e-9  # metres of slack on the reach: far above rounding (1e-17 m), far below a grid step


@numba.njit(cache=True, nogil=True)
def _scan(points, partners, X, Y, Z, start, pair_j, tau2, out):  # pragma: no cover - compiled
    """out[a, b, c, p] = min over p's listed partners q of the squared distance of points[p] + (X[a], Y[b],
    Z[c]) to q, where below ``tau2`` (out starts at inf and keeps it elsewhere)."""
    n0, n1, n2 = len(X), len(Y), len(Z)
    dx2 = np.empty(n0)
    dy2 = np.empty(n1)
    dz2 = np.empty(n2)
    best = np.empty((n0, n1, n2))
    for p in range(points.shape[0]):
        best[:] = np.inf
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        for k in range(start[p], start[p + 1]):
            q = pair_j[k]
            qx, qy, qz = partners[q, 0], partners[q, 1], partners[q, 2]
            for a in range(n0):
                d = (px + X[a]) - qx
                dx2[a] = d * d
            for b in range(n1):
                d = (py + Y[b]) - qy
                dy2[b] = d * d
            for c in range(n2):
                d = (pz + Z[c]) - qz
                dz2[c] = d * d
            for a in range(n0):
                if dx2[a] >= tau2:
                    continue
                for b in range(n1):
                    s = dx2[a] + dy2[b]
                    if s >= tau2:
                        continue
                    for c in range(n2):
                        v = s + dz2[c]
                        if v < best[a, b, c]:
                            best[a, b, c] = v
        for a in range(n0):
            for b in range(n1):
                for c in range(n2):
                    if best[a, b, c] < tau2:
                        out[a, b, c, p] = best[a, b, c]


def lattice_nearest_sq(
    points: np.ndarray,
    partners: np.ndarray,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray],
    tau_m: float,
) -> np.ndarray:
    """Squared distance (m^2) from every ``points[p] + (axes[0][a], axes[1][b], axes[2][c])`` (points (P, 3),
    axes three (n_k,) arrays of shifts, metres) to its nearest of ``partners`` (M, 3) where that is closer
    than ``tau_m``, inf elsewhere: (n0, n1, n2, P)."""
    from scipy.spatial import cKDTree

    points = np.ascontiguousarray(points, dtype=float)
    partners = np.ascontiguousarray(partners, dtype=float)
    X, Y, Z = (np.ascontiguousarray(a, dtype=float) for a in axes)
    out = np.full((len(X), len(Y), len(Z), len(points)), np.inf)
    if len(points) == 0 or len(partners) == 0 or 0 in out.shape:
        return out
    # Every partner within tau_m of some shifted copy of a point lies in the box around the point moved by
    # the grid's middle shift, half the grid's widest extent plus tau_m across (Chebyshev distance).
    lo = np.array([X.min(), Y.min(), Z.min()])
    hi = np.array([X.max(), Y.max(), Z.max()])
    reach = 0.5 * float(np.max(hi - lo)) + float(tau_m) + _EPS_M
    pairs = cKDTree(points + 0.5 * (lo + hi)).sparse_distance_matrix(
        cKDTree(partners), reach, p=np.inf, output_type="ndarray"
    )
    i, j = pairs["i"].astype(np.intp), pairs["j"].astype(np.intp)
    order = np.argsort(i, kind="stable")
    count = np.bincount(i, minlength=len(points))
    start = np.concatenate([[0], np.cumsum(count)]).astype(np.intp)
    _scan(points, partners, X, Y, Z, start, j[order], float(tau_m) ** 2, out)
    return out
