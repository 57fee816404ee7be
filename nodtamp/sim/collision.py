"""Simulator-side convex decompositions for shapes whose VHACD decomposition is too coarse.

VHACD (``ShapeInstance.collision_obj``) decomposes the ToolHang tool into 5 hulls that fill its ring's
hole out to ~10 mm from the centre (the real hole is >= 13.5 mm), so the ring would never pass over the
hook's tip. For tools this module writes an exact decomposition instead: 20 convex sectors of the
torus (octagonal tube sections with a flat face towards the centre; the sectors' chords narrow the hole
by r_in (1 - cos(pi / 20)) ~ 0.2 mm) plus the handle box. The hook frame gets exact cylinders too
(VHACD's hulls bulge ~1 mm, a large share of the 2-3 mm the ring has around the hook's tip). Cached
next to the other meshes.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import trimesh

from nodtamp.shapes import HangFrame, ShapeInstance, Tool

__all__ = ["frame_convex_parts", "sim_collision_obj", "tool_convex_parts"]

RING_SECTORS = 20
TUBE_POINTS = 8
SIM_COLLISION_VERSION = 2


def tool_convex_parts(tool: Tool) -> list[np.ndarray]:
    """Point sets (object frame, metres) whose convex hulls make up the tool: torus sectors + handle box."""
    R, r, zc = tool.ring_major_radius, tool.ring_bar_radius, tool.ring_bar_radius
    # The tube's cross-section is an octagon circumscribing the circle with a flat face towards the ring's
    # centre, so the hole keeps its radius (within the sectors' chord, 0.2 mm) while each hull stays small.
    phi = np.pi + np.pi / TUBE_POINTS + np.linspace(0, 2 * np.pi, TUBE_POINTS, endpoint=False)
    r_poly = r / np.cos(np.pi / TUBE_POINTS)
    parts = []
    thetas = np.linspace(0, 2 * np.pi, RING_SECTORS + 1)
    for t0, t1 in zip(thetas[:-1], thetas[1:], strict=True):
        pts = []
        for t in (t0, t1):
            radial = R + r_poly * np.cos(phi)
            pts.append(np.stack([radial * np.cos(t), radial * np.sin(t), zc + r_poly * np.sin(phi)], 1))
        parts.append(np.concatenate(pts))
    (lo, hi) = tool._handle_box()
    parts.append(
        np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    )
    return parts


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """Points of a circumscribed n-gon prism around the segment p0-p1 (its hull contains the cylinder)."""
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)  # circumscribed: the prism contains the cylinder
    ring = (radius / np.cos(np.pi / n)) * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
    return np.concatenate([p0 + ring, p1 + ring])


def frame_convex_parts(frame: HangFrame) -> list[np.ndarray]:
    """Peg, hook arm and tip as three convex prisms (object frame, metres)."""
    from nodtamp.shapes.toolhang import TIP_RADIUS_FRAC

    z = frame.arm_z
    return [
        _cylinder(np.zeros(3), np.array([0.0, 0.0, frame.peg_length]), frame.peg_radius),
        _cylinder(np.array([0.0, 0.0, z]), np.array([frame.arm_length, 0.0, z]), frame.arm_radius),
        _cylinder(
            np.array([frame.tip_x, 0.0, z]),
            np.array([frame.tip_x, 0.0, z + frame.tip_height]),
            TIP_RADIUS_FRAC * frame.arm_radius,
        ),
    ]


def _write_hulls(parts: list[np.ndarray], path: Path) -> None:
    lines = [f"# nodtamp simulator convex decomposition, {len(parts)} hulls"]
    offset = 1
    for i, points in enumerate(parts):
        hull = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
        lines.append(f"o convex_{i}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in hull.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.faces]
        offset += len(hull.vertices)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)  # atomic: concurrent readers never see a partial file


def sim_collision_obj(instance: ShapeInstance, cache_dir: str | os.PathLike[str]) -> Path:
    """Collision OBJ (one ``o`` block per convex hull) for the simulator: the exact decompositions above for
    tools and hook frames, ``instance.collision_obj(cache_dir)`` otherwise."""
    if isinstance(instance, Tool):
        parts = tool_convex_parts
    elif isinstance(instance, HangFrame):
        parts = frame_convex_parts  # type: ignore[assignment]
    else:
        return instance.collision_obj(cache_dir)
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{instance.category}-{instance.param_hash()}-sim-collision-v{SIM_COLLISION_VERSION}.obj"
    if not path.exists():
        _write_hulls(parts(instance), path)  # type: ignore[arg-type]
    return path
