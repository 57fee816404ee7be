"""Point-cloud registration: paired rigid fits, local and global ICP, coarse search, Chamfer distance.

Every function takes plain (N, 3) point arrays in one frame (metres) and returns rigid transforms
(4, 4) that move the source onto the target, ``T_target_source``; nothing here knows where the clouds
came from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from nodtamp.digest import kept
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.perception.lattice import lattice_nearest_sq

__all__ = [
    "SHIFT_PRICE",
    "chamfer_distance",
    "coarse_register",
    "register_clouds",
    "register_local",
    "rigid_fit",
]


def chamfer_distance(a: np.ndarray, b: np.ndarray, cap_m: float | None = None) -> float:
    """Symmetric Chamfer distance (metres): the mean of the mean nearest-neighbour distances a -> b and
    b -> a, for point sets (N, 3) and (M, 3); each distance capped at ``cap_m`` when given."""
    from scipy.spatial import cKDTree

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        raise InvalidInputError("chamfer_distance inputs", (len(a), len(b)), "two non-empty point sets")
    d_ab, d_ba = cKDTree(b).query(a)[0], cKDTree(a).query(b)[0]
    if cap_m is not None:
        d_ab, d_ba = np.minimum(d_ab, cap_m), np.minimum(d_ba, cap_m)
    return float(0.5 * (d_ab.mean() + d_ba.mean()))


def rigid_fit(A: np.ndarray, B: np.ndarray, dof: str = "se3") -> np.ndarray:
    """Least-squares rigid ``T`` (4, 4) with ``T @ A[i] ~ B[i]`` for paired points A, B (N, 3).

    ``dof="se3"``: Kabsch; ``"xyz_yaw"``: rotation only about world z (upright objects), closed form;
    ``"xyz"``: translation only.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    ma, mb = A.mean(0), B.mean(0)
    a, b = A - ma, B - mb
    if dof == "xyz":
        R = np.eye(3)
    elif dof == "xyz_yaw":
        cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
        yaw = math.atan2(cross, float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
        c, s_ = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    elif dof == "se3":
        U, _, Vt = np.linalg.svd(a.T @ b)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
    else:
        raise UnknownNameError("pose family (dof)", dof, ("se3", "xyz_yaw", "xyz"))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, mb - R @ ma
    return T


def register_local(
    source: np.ndarray,
    target: np.ndarray,
    centre: np.ndarray,
    radius: float,
    *,
    dof: str = "xyz_yaw",
    iters: int = 30,
    pair_m: tuple[float, float] = (0.025, 0.006),
    min_pairs: int = 20,
    grid_m: float = 0.02,
) -> tuple[np.ndarray, float, int] | None:
    """Local ICP: the rigid correction ``T`` (4, 4, world) that moves the ball of ``source`` (N, 3) around
    ``centre`` (3,) -- one object's cloud already roughly in place -- onto the same ball of ``target``
    (M, 3), both balls ``radius`` metres.

    The target's ball follows the moving centre (re-cut every step) and points are paired both ways
    (source to target and target to source): where the source's end of a part (a peg's tip) lies short
    of the target's, the target's extra end pulls it along until the same length of the part, end
    included, lies in both balls -- one-way pairs would leave it anywhere along the part. Pairs farther
    apart than a gate are ignored; the gate shrinks from ``pair_m[0]`` to ``pair_m[1]`` metres over the
    first half of the iterations. The translation is then finished by a grid search within
    +-``grid_m`` (0 skips it) on the truncated two-way Chamfer distance of the balls (5 mm cap per
    point). Returns ``(T, cost_m, n_pairs)``: that distance at ``T`` (comparable between starts) and the
    pairs of the last ICP step; None when fewer than ``min_pairs`` pairs remain either way.

    A pure function of its inputs, so its answers are kept by a digest of them (:func:`nodtamp.digest.kept`):
    a planner that adapts one skill twice in the same belief (a look-ahead, then the step itself)
    registers once.
    """
    src, tgt = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if src.ndim != 2 or src.shape[1] != 3 or tgt.ndim != 2 or tgt.shape[1] != 3:
        raise InvalidInputError("register_local inputs", (src.shape, tgt.shape), "two (N, 3) point sets")
    centre = np.asarray(centre, dtype=float)
    return _register_local(src, tgt, centre, float(radius), dof, int(iters), tuple(map(float, pair_m)),
                           int(min_pairs), float(grid_m))


# A local ICP step that moves the source by less than this (metres, and rotation-matrix entries) with the
# gate at its final width has reached its fixed point (such steps are round-off, ~1e-16).
ICP_FIXED_POINT = 1e-12


@kept(128)
def _register_local(
    src: np.ndarray, tgt: np.ndarray, centre: np.ndarray, radius: float, dof: str, iters: int,
    pair_m: tuple[float, float], min_pairs: int, grid_m: float,
) -> tuple[np.ndarray, float, int] | None:
    """:func:`register_local` on checked inputs (kept: see there)."""
    from scipy.spatial import cKDTree

    src = src[np.linalg.norm(src - centre, axis=1) <= radius]
    if len(src) < min_pairs:
        return None
    tree_all, tree_src = cKDTree(tgt), cKDTree(src)
    T = np.eye(4)
    n = 0
    cut, tree_piece = None, None
    for k in range(iters):
        gate = pair_m[0] + (pair_m[1] - pair_m[0]) * min(1.0, k / max(1, iters // 2))
        moved = src @ T[:3, :3].T + T[:3, 3]
        ball = tree_all.query_ball_point(T[:3, :3] @ centre + T[:3, 3], radius)
        if ball != cut:  # most steps cut the same piece as the last: its tree is kept
            cut, piece = ball, tgt[ball]
            tree_piece = cKDTree(piece)
        if len(piece) < min_pairs:
            return None
        # Pairs beyond the gate are dropped, so each search stops at the gate (a hair wider, so a pair at
        # exactly the gate is found as by an unbounded search); nearer partners come out the same.
        bound = gate * (1.0 + 1e-9)
        d_st, j_st = tree_piece.query(moved, distance_upper_bound=bound)
        # The moved source's nearest points to the piece are the source's nearest to the piece moved back.
        d_ts, j_ts = tree_src.query((piece - T[:3, 3]) @ T[:3, :3], distance_upper_bound=bound)
        keep_s, keep_t = d_st <= gate, d_ts <= gate
        n = int(min(keep_s.sum(), keep_t.sum()))
        if n < min_pairs:
            return None
        A = np.concatenate([moved[keep_s], moved[j_ts[keep_t]]])
        B = np.concatenate([piece[j_st[keep_s]], piece[keep_t]])
        dT = rigid_fit(A, B, dof)
        T = dT @ T
        if k >= iters // 2 and np.abs(dT - np.eye(4)).max() < ICP_FIXED_POINT:
            break  # the gate no longer shrinks and the pairs no longer move: every further step is this one
    moved = src @ T[:3, :3].T + T[:3, 3]
    shift, cost = _best_translation(moved, tgt, T[:3, :3] @ centre + T[:3, 3], radius, grid_m)
    T[:3, 3] += shift
    return T, cost, n


SHIFT_PRICE = 0.01  # metres of truncated Chamfer distance per metre of shift in _best_translation


def _best_translation(
    src: np.ndarray,
    tgt: np.ndarray,
    centre: np.ndarray,
    radius: float,
    span_m: float,
    tau_m: float = 0.005,
    steps_m: tuple[float, ...] = (0.005, 0.001),
    max_points: int = 400,
    *,
    reference: bool = False,
) -> tuple[np.ndarray, float]:
    """Translation (3,) within +-``span_m`` (0: none) minimising the truncated two-way Chamfer distance
    between the balls of ``src`` and ``tgt`` around ``centre`` (the target's ball moving with the shift),
    coarse to fine over the grid ``steps_m``, and that distance (metres; points farther than ``tau_m``
    from any partner cost ``tau_m``). Each grid is scored by :func:`_grid_costs`; ``reference=True``
    scores it with one tree query per point and shift instead (the slower original, bit for bit the same
    scores: kept to check the fast path against)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    s_ball = src[np.linalg.norm(src - centre, axis=1) <= radius]
    cand = tgt[np.linalg.norm(tgt - centre, axis=1) <= radius + span_m + steps_m[0]]
    if len(s_ball) > max_points:
        s_ball = s_ball[rng.choice(len(s_ball), max_points, replace=False)]
    if len(cand) > 2 * max_points:
        cand = cand[rng.choice(len(cand), 2 * max_points, replace=False)]
    if len(s_ball) < 3 or len(cand) < 3:
        return np.zeros(3), 2 * tau_m
    tree_c, tree_s = cKDTree(cand), cKDTree(s_ball)

    def costs(ts: np.ndarray) -> np.ndarray:
        """The distance at each of the translations ``ts`` (G, 3), all in one batched tree query each way."""
        d1, _ = tree_c.query((s_ball[None] + ts[:, None]).reshape(-1, 3), distance_upper_bound=tau_m)
        c1 = np.minimum(d1, tau_m).reshape(len(ts), len(s_ball)).mean(1)
        # The target's ball moves with the shift: cand point j counts for shift g when within the radius.
        inside = np.linalg.norm(cand[None] - (centre + ts)[:, None], axis=2) <= radius  # (G, C)
        g, j = np.nonzero(inside)
        d2, _ = tree_s.query(cand[j] - ts[g], distance_upper_bound=tau_m)  # the shifted source, unshifted
        n = np.bincount(g, minlength=len(ts))
        c2 = np.bincount(g, weights=np.minimum(d2, tau_m), minlength=len(ts)) / np.maximum(n, 1)
        return np.where(n > 0, c1 + c2, 2 * tau_m)

    best, half = np.zeros(3), span_m
    for step in steps_m if span_m > 0 else ():
        ax = np.arange(-half, half + 1e-9, step)
        grid = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3) + best
        if reference:
            cost = costs(grid)
        else:
            cost = _grid_costs(s_ball, cand, centre, radius, (ax + best[0], ax + best[1], ax + best[2]), tau_m)
        # A flat patch costs the same wherever it slides: a small price on the shift keeps it in place
        # (1 cm costs 0.1 mm of Chamfer distance) instead of drifting to the grid's first corner.
        score = cost + SHIFT_PRICE * np.linalg.norm(grid, axis=1)
        best = grid[int(np.argmin(score))]
        half = step
    return best, float(costs(best[None])[0])



def _grid_costs(
    s_ball: np.ndarray,
    cand: np.ndarray,
    centre: np.ndarray,
    radius: float,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray],
    tau_m: float,
) -> np.ndarray:
    """The truncated two-way Chamfer distance of :func:`_best_translation` (metres) at every shift of the
    grid ``axes`` (three (n,) arrays; shift g = (a * n + b) * n + c is ``(X[a], Y[b], Z[c])``, the order of
    ``meshgrid(..., indexing="ij")``), for the source ball ``s_ball`` (N, 3) and the target's candidates
    ``cand`` (C, 3): (n**3,).

    Bit for bit the scores of one tree query per point and shift (:func:`lattice_nearest_sq` takes the
    tree's own floating-point steps) with the sums taken in the same order, so ties break the same way.
    """
    X, Y, Z = (np.asarray(a, dtype=float) for a in axes)
    G, N, C = len(X) * len(Y) * len(Z), len(s_ball), len(cand)
    tau2 = tau_m * tau_m
    d1 = lattice_nearest_sq(s_ball, cand, (X, Y, Z), tau_m).reshape(G, N)  # the shifted source, s + t
    c1 = np.minimum(np.where(d1 < tau2, np.sqrt(d1), np.inf), tau_m).mean(1)
    d2 = lattice_nearest_sq(cand, s_ball, (-X, -Y, -Z), tau_m).reshape(G, C)  # the target moved back, c - t
    inside = _inside(cand, centre, radius, X, Y, Z)
    g, _ = np.nonzero(inside)
    d2 = d2[inside]
    n = np.bincount(g, minlength=G)
    c2 = np.bincount(g, weights=np.minimum(np.where(d2 < tau2, np.sqrt(d2), np.inf), tau_m), minlength=G)
    return np.where(n > 0, c1 + c2 / np.maximum(n, 1), 2 * tau_m)


def _inside(cand: np.ndarray, centre: np.ndarray, radius: float, X: np.ndarray, Y: np.ndarray, Z: np.ndarray):
    """(G, C) bool: target point j lies within ``radius`` of ``centre`` moved by shift g (the grid of
    :func:`_grid_costs`), exactly as ``norm(cand - (centre + t)) <= radius``: the squares are summed per
    axis (separable, no (G, C, 3) array) and only the pairs within rounding of the sphere are redone the
    reference's way."""
    e2 = [(cand[:, k][None] - (centre[k] + ax)[:, None]) ** 2 for k, ax in enumerate((X, Y, Z))]  # (n_k, C)
    sq = (e2[0][:, None, None] + e2[1][None, :, None]) + e2[2][None, None]
    sq = sq.reshape(-1, len(cand))
    r2 = radius * radius
    inside = sq <= r2
    unsure = np.abs(sq - r2) <= 1e-9 * r2 + 1e-18
    if unsure.any():
        g, j = np.nonzero(unsure)
        nz = len(Y) * len(Z)
        t = np.column_stack([X[g // nz], Y[(g // len(Z)) % len(Y)], Z[g % len(Z)]])
        inside[g, j] = np.linalg.norm(cand[j] - (centre + t), axis=1) <= radius
    return inside


def _registration_inputs(
    what: str, source: np.ndarray, target: np.ndarray, n_points: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Both clouds checked ((N >= 3, 3) each, else an error naming ``what``) and subsampled to at most
    ``n_points`` (seeded)."""
    src, tgt = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if src.ndim != 2 or src.shape[1] != 3 or tgt.ndim != 2 or tgt.shape[1] != 3 or len(src) < 3 or len(tgt) < 3:
        raise InvalidInputError(f"{what} inputs", (src.shape, tgt.shape), "two (N >= 3, 3) point sets")
    rng = np.random.default_rng(seed)
    src = src[rng.choice(len(src), min(n_points, len(src)), replace=False)]
    tgt = tgt[rng.choice(len(tgt), min(n_points, len(tgt)), replace=False)]
    return src, tgt


def coarse_register(
    source: np.ndarray,
    target: np.ndarray,
    *,
    turns_deg: Sequence[float] = tuple(range(0, 360, 15)),
    span_m: float = 0.04,
    step_m: float = 0.02,
    tau_m: float = 0.015,
    n_points: int = 400,
    keep: int = 3,
    seed: int = 0,
    reference: bool = False,
) -> list[tuple[float, np.ndarray]]:
    """Exhaustive coarse alignment of ``source`` (N, 3) onto ``target`` (M, 3): every turn about the
    vertical through the source's mean (``turns_deg``) times every shift of the aligned means on a grid
    within +-``span_m`` (``step_m`` apart), scored by the two-way Chamfer distance truncated at ``tau_m``
    (metres; of the grid's order, so that a thin part a grid step off still scores). Returns the
    ``keep`` best ``(cost_m, T_target_source)``, best first, one per turn: starts for a local
    registration where ICP from the aligned means alone falls into the wrong basin (a thin part seen
    from other sides than the source, its mean a few centimetres off). All shifts of a turn are scored at
    once (:func:`lattice_nearest_sq`); ``reference=True`` scores them one tree query per shift (the slower
    original, the same scores to rounding: kept to check the fast path against)."""
    from scipy.spatial import cKDTree

    src, tgt = _registration_inputs("coarse_register", source, target, n_points, seed)
    mu_s, mu_t = src.mean(0), tgt.mean(0)
    tree_t, tree_s = cKDTree(tgt), cKDTree(src - mu_s)
    ax = np.arange(-span_m, span_m + 1e-9, step_m)
    shifts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    out = []
    for turn in turns_deg:
        a = np.radians(turn)
        R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        turned = (src - mu_s) @ R.T
        if reference:
            best = (np.inf, np.zeros(3))
            for t in shifts:
                d1, _ = tree_t.query(turned + mu_t + t, distance_upper_bound=tau_m)
                d2, _ = tree_s.query((tgt - mu_t - t) @ R, distance_upper_bound=tau_m)  # target in the source frame
                cost = float(np.minimum(d1, tau_m).mean() + np.minimum(d2, tau_m).mean())
                if cost < best[0]:
                    best = (cost, t)
        else:
            # Every shift at once: the turned source moved by t against the target, and the target moved back
            # by t against the turned source (the same distances as the target turned into the source's frame).
            d1 = lattice_nearest_sq(turned + mu_t, tgt, (ax, ax, ax), tau_m).reshape(len(shifts), -1)
            d2 = lattice_nearest_sq(tgt - mu_t, turned, (-ax, -ax, -ax), tau_m).reshape(len(shifts), -1)
            costs = np.minimum(np.sqrt(d1), tau_m).mean(1) + np.minimum(np.sqrt(d2), tau_m).mean(1)
            g = int(np.argmin(costs))  # the first of equal ones, as the loop keeps
            best = (float(costs[g]), shifts[g])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = mu_t + best[1] - R @ mu_s
        out.append((best[0], T))
    out.sort(key=lambda c: c[0])
    return out[:keep]


def register_clouds(
    source: np.ndarray, target: np.ndarray, *, n_yaw: int = 8, iters: int = 30, n_points: int = 600, seed: int = 0
) -> tuple[np.ndarray, float]:
    """Rigid registration ``T_target_source`` (4, 4) of a source cloud (N, 3) onto a target cloud (M, 3).

    Point-to-point ICP (Kabsch steps on nearest neighbours, symmetric: both directions' correspondences)
    from ``n_yaw`` starts rotated about world z around the aligned means -- tabletop objects rest upright,
    so their pose differs mostly by a yaw. Returns the best pose and its symmetric Chamfer distance
    (metres). Used by the shape-agnostic baselines: a different shape only aligns approximately.
    """
    from scipy.spatial import cKDTree

    src, tgt = _registration_inputs("register_clouds", source, target, n_points, seed)
    tree_t = cKDTree(tgt)
    mu_s, mu_t = src.mean(0), tgt.mean(0)
    best_T, best_d = np.eye(4), np.inf
    for k in range(n_yaw):
        a = 2 * np.pi * k / n_yaw
        c, s = np.cos(a), np.sin(a)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        t = mu_t - R @ mu_s
        for _ in range(iters):
            moved = src @ R.T + t
            _, i_st = tree_t.query(moved)
            _, i_ts = cKDTree(moved).query(tgt)
            T_fit = rigid_fit(np.concatenate([src, src[i_ts]]), np.concatenate([tgt[i_st], tgt]))
            R, t = T_fit[:3, :3], T_fit[:3, 3]
        moved = src @ R.T + t
        d = 0.5 * (tree_t.query(moved)[0].mean() + cKDTree(moved).query(tgt)[0].mean())
        if d < best_d:
            best_d = d
            best_T = np.eye(4)
            best_T[:3, :3], best_T[:3, 3] = R, t
    return best_T, float(best_d)
