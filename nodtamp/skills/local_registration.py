"""Local registration of a demo's points onto observed ones, for the corrections outside the paper.

The blurry field finds the right region a centimetre off, the points are sharp: these register the demo's
own cloud, carried by where ndf-optimize says the demo relation lands, onto the observation --
:func:`local_correction` on the region where two objects meet, :func:`target_heading` on a whole target
for its heading, :func:`target_registration` on a whole object from a coarse search when the field failed.
Used by :mod:`nodtamp.skills.placement_correction` and :mod:`nodtamp.skills.grasp_correction`; the gates
and constants are fields of :class:`~nodtamp.skills.corrections.Corrections`. Points are world-frame
``(N, 3)`` arrays in metres; poses ``(4, 4)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from nodtamp.geometry import invert_pose
from nodtamp.perception import coarse_register, register_local
from nodtamp.skills.corrections import Corrections

__all__ = ["local_correction", "local_fits", "near", "target_heading", "target_registration", "turn_about", "yaw"]


def local_fits(
    demo_points: np.ndarray,
    region: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
    dof: str,
    turns_deg: tuple[float, ...],
    passes: int | None = None,
    grid_m: float = 0.02,
    *,
    corrections: Corrections | None = None,
) -> list[tuple[int, float, np.ndarray]]:
    """The local registrations behind :func:`local_correction`, one per start that passes its gates:
    ``(index into turns_deg, registration cost, world correction (4, 4))``; ``passes`` (default
    ``corrections.local_passes``) and ``grid_m`` (the translation search of
    :func:`nodtamp.perception.register_local`) as there."""
    c = corrections or Corrections()
    passes = c.local_passes if passes is None else passes
    region = np.asarray(region, dtype=float)
    pts = np.asarray(points, dtype=float)
    if len(region) < 3:
        return []
    radius = float(np.linalg.norm(region - region.mean(0), axis=1).max()) + c.local_margin_m
    pivot = pts.mean(0)
    out = []
    for k, turn_deg in enumerate(turns_deg):
        S = turn_about(np.radians(turn_deg), pivot)
        M = S @ np.asarray(T_new, dtype=float) @ invert_pose(np.asarray(T_demo, dtype=float))
        src = np.asarray(demo_points, dtype=float) @ M[:3, :3].T + M[:3, 3]
        centre = M[:3, :3] @ region.mean(0) + M[:3, 3]
        C, cost = np.eye(4), None
        for _ in range(passes):  # the balls are re-cut about the moved region on every pass
            fit = register_local(
                src @ C[:3, :3].T + C[:3, 3], pts, C[:3, :3] @ centre + C[:3, 3], radius, dof=dof, grid_m=grid_m
            )
            if fit is None:
                break
            C, cost = fit[0] @ C, fit[1]
            if np.linalg.norm(fit[0][:3, 3]) < 5e-4 and np.allclose(fit[0][:3, :3], np.eye(3), atol=1e-3):
                break
        if cost is None:
            continue
        # How far the region itself moves (a turn about the world origin, or about a far-away pose origin,
        # would read as a large shift).
        shift = np.linalg.norm(C[:3, :3] @ centre + C[:3, 3] - centre)
        turn = np.degrees(np.arccos(np.clip((np.trace(C[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
        if shift > c.max_local_shift_m or turn > c.max_local_turn_deg:
            continue
        out.append((k, float(cost), C @ S))
    return out


def turn_about(angle: float, pivot: np.ndarray) -> np.ndarray:
    """(4, 4) turn by ``angle`` (rad) about the vertical through ``pivot`` (3,)."""
    S = np.eye(4)
    S[:3, :3] = [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    S[:3, 3] = pivot - S[:3, :3] @ pivot
    return S


def yaw(R: np.ndarray) -> float:
    """Angle (rad, in [-pi, pi]) of a rotation (3, 3) about the vertical: where it turns the x-axis."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def near(points: np.ndarray, others: np.ndarray, radius: float) -> np.ndarray:
    """Rows of ``points`` (N, 3) within ``radius`` of any of ``others`` (M, 3)."""
    d, _ = cKDTree(np.asarray(others, dtype=float)).query(np.asarray(points, dtype=float))
    return np.asarray(points)[d <= radius]


def local_correction(
    demo_points: np.ndarray,
    region: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
    dof: str = "xyz_yaw",
    turns_deg: tuple[float, ...] = (0.0,),
    *,
    corrections: Corrections | None = None,
) -> np.ndarray | None:
    """World correction ``C`` (4, 4) so that ``C @ T_new`` puts the observed ``points`` (M, 3) where the
    demo's cloud ``demo_points`` (N, 3, world at demo time) was relative to the demo pose ``T_demo``,
    judged on the ball around ``region`` (R, 3; demo points where the objects meet).

    The demo cloud is carried by ``T_new @ inv(T_demo)`` (where ndf-optimize says the demo relation
    lands) and its ball registered locally onto the observation (:func:`nodtamp.perception.register_local`):
    the blurry field finds the right region a centimetre off, the points are sharp -- the object-object
    counterpart of :func:`~nodtamp.skills.grasp_correction.contact_shift`. ``turns_deg``: also start from
    ``T_new`` turned by these angles about the vertical through the observed cloud's mean (the field can
    put an elongated object's query frame on it the wrong way round); a turned start wins only with a
    clearly lower registration cost (``Corrections.turn_win_ratio``). None when there is too little overlap
    or the correction is larger than ``max_local_shift_m`` / ``max_local_turn_deg`` from its start.
    """
    c = corrections or Corrections()
    fits = local_fits(demo_points, region, T_demo, T_new, points, dof, turns_deg, corrections=c)
    if not fits:
        return None
    return min(fits, key=lambda f: f[1] if f[0] == 0 else f[1] / c.turn_win_ratio)[2]


def target_heading(
    demo_points: np.ndarray,
    T_demo: np.ndarray,
    T_new: np.ndarray,
    points: np.ndarray,
    *,
    corrections: Corrections | None = None,
) -> np.ndarray | None:
    """World correction ``C`` (4, 4) of a key pose's heading on its target: the demo's whole target cloud
    ``demo_points`` (N, 3), carried by the key pose, registered onto the observed target ``points`` (M, 3)
    from headings around ndf-optimize's and from the demo's own heading in the world.

    The field places a pose on a target to a centimetre but its heading about the vertical only to tens
    of degrees where the shape near the contact says nothing about it (measured on ToolHang, 6 scenes: the
    frame in its stand 10-63 deg off the demo relation -- a round peg in a round hole -- which left the
    hook beyond the arm's reach; the registration cost of the 5 cm about the hole is flat in heading).
    The whole target does fix it, up to its symmetry (a square stand's four sides). The headings are
    tried every ``heading_step_deg`` within ``heading_span_deg`` of the field's (translation-only
    registrations), the best polished with its heading free; among headings that register about equally
    well (costs within ``heading_tie_ratio``) the one nearest the demo's world heading is taken -- the
    demonstrator reached the next skill from there. None when no start registers within the gates of
    :func:`local_correction`.
    """
    c = corrections or Corrections()
    rng = np.random.default_rng(0)
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    # Headings are told apart by the whole shape; a subsample keeps each of the starts cheap.
    if len(demo_points) > c.heading_points:
        demo_points = demo_points[rng.choice(len(demo_points), c.heading_points, replace=False)]
    if len(points) > c.heading_points:
        points = points[rng.choice(len(points), c.heading_points, replace=False)]
    R_demo, R_new = np.asarray(T_demo, dtype=float)[:3, :3], np.asarray(T_new, dtype=float)[:3, :3]
    # The key poses are searched as the demo's turned about the vertical, so R_new @ R_demo^T is such a turn.
    to_demo = -float(np.degrees(yaw(R_new @ R_demo.T)))
    grid = np.arange(-c.heading_span_deg, c.heading_span_deg + 1e-9, c.heading_step_deg)
    turns = (to_demo, *(float(t) for t in grid))
    fits = local_fits(demo_points, demo_points, T_demo, T_new, points, "xyz", turns, passes=1, grid_m=0.0,
                      corrections=c)
    if not fits:
        return None
    best = min(f[1] for f in fits)

    def off_demo(C: np.ndarray) -> float:
        return abs(yaw(C[:3, :3] @ R_new @ R_demo.T))

    chosen = min((f for f in fits if f[1] * c.heading_tie_ratio <= best), key=lambda f: off_demo(f[2]))[2]
    polish = local_fits(demo_points, demo_points, T_demo, chosen @ T_new, points, "xyz_yaw", (0.0,), corrections=c)
    return polish[0][2] @ chosen if polish else chosen


POLISH_PASSES = 3  # local registration passes of target_registration's final, full-pose polish


def target_registration(
    demo_points: np.ndarray,
    T_demo: np.ndarray,
    points: np.ndarray,
    *,
    corrections: Corrections | None = None,
) -> np.ndarray | None:
    """A key pose (4, 4) from the demo relation on the registered target: the demo's whole target cloud
    ``demo_points`` (N, 3) registered onto the observed ``points`` (M, 3) -- the best ``fallback_starts`` of
    a coarse search over headings and shifts (:func:`nodtamp.perception.coarse_register`), each refined
    locally (``xyz_yaw``), the lowest cost polished in the full pose (``se3``: the target may lean) -- and
    ``T_demo`` carried by that transform. None when
    no start registers within the gates of :func:`local_correction`.

    The fallback for a key pose the field got wholly wrong: a frame seen lying on the table and moved by
    the plan into its stand shows other sides than the standing frame of the demo, and the field put the
    tool's ring 8-10 cm below the hook and turned half round (ToolHang, 3 scenes; with the frame observed
    standing, 5-7 mm and 2-4 deg). Shape differences between instances stay unadapted here, which is why it
    is only the fallback.
    """
    c = corrections or Corrections()
    demo_points, points = np.asarray(demo_points, dtype=float), np.asarray(points, dtype=float)
    T_demo = np.asarray(T_demo, dtype=float)
    fits = []
    for _, M in coarse_register(demo_points, points, keep=c.fallback_starts):
        T_start = M @ T_demo
        fits += [(T_start, f) for f in local_fits(
            demo_points, demo_points, T_demo, T_start, points, "xyz_yaw", (0.0,), passes=2, grid_m=0.0,
            corrections=c,
        )]
    if not fits:
        return None
    T_start, (_, _, C) = min(fits, key=lambda f: f[1][1])
    T_best = C @ T_start
    # The polish may tilt: a target that was itself put down (a frame in its stand's 5 mm clearance) leans
    # by a few degrees, differently in the demo and here, and a relation carried upright from the demo's
    # leaning target is that many degrees off on this one (a hang's ring pitched 7 deg against the hook).
    polish = local_fits(demo_points, demo_points, T_demo, T_best, points, "se3", (0.0,), passes=POLISH_PASSES,
                        grid_m=0.0, corrections=c)
    return polish[0][2] @ T_best if polish else T_best
