"""manifold3d solid primitives and their exact analytic inside tests (the occupancy of the same shape).

Each ``m_*`` builder has an ``in_*`` inside test (or an analytic formula in the family's ``_inside``) that
agrees with the faceted mesh within the 0.5 mm budget; ``manifold_to_trimesh`` turns the boolean result into
a checked watertight mesh. Lengths in metres.
"""

from __future__ import annotations

import manifold3d
import numpy as np
import trimesh

# 96 segments keep the chord error of a 5 cm radius circle at 0.027 mm, far below the 0.5 mm budget
# between the faceted mesh and the analytic occupancy.
CIRCULAR_SEGMENTS = 96
# Tube cross-sections (torus bars) are small (<= 7 mm radius): 48 segments give < 0.02 mm chord error.
TUBE_SEGMENTS = 48
# Geodesic spheres: the chord error of a 10 cm sphere with 128 segments is ~0.03 mm.
SPHERE_SEGMENTS = 128

# Cutting primitives (cavities, holes) overshoot the faces they open by this much, so that no coplanar
# faces reach the boolean kernel.
CUT_EPS = 0.002


def m_frustum(
    z0: float, z1: float, r0: float, r1: float, segments: int = CIRCULAR_SEGMENTS
) -> manifold3d.Manifold:
    """Solid frustum about the z-axis from z0 (radius r0) to z1 (radius r1)."""
    return manifold3d.Manifold.cylinder(z1 - z0, r0, r1, segments).translate((0.0, 0.0, z0))


def m_box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> manifold3d.Manifold:
    """Axis-aligned solid box with corners ``lo`` and ``hi`` (metres)."""
    size = tuple(float(h - l) for l, h in zip(lo, hi, strict=True))
    return manifold3d.Manifold.cube(size).translate(tuple(float(v) for v in lo))


def m_torus_z(major: float, minor: float) -> manifold3d.Manifold:
    """Torus centred at the origin with its ring in the x-y plane (ring axis = z)."""
    ring = manifold3d.CrossSection.circle(minor, TUBE_SEGMENTS).translate((major, 0.0))
    return ring.revolve(CIRCULAR_SEGMENTS)


def in_torus_z(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, major: float, minor: float) -> np.ndarray:
    """Inside test of ``m_torus_z`` for offsets (dx, dy, dz) from the torus centre."""
    r_tube = np.sqrt(dx * dx + dy * dy) - major  # distance from the tube's centre circle, in the plane
    return r_tube * r_tube + dz * dz <= minor * minor


def in_box(p: np.ndarray, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """Inside test of the axis-aligned box [lo, hi] for (N, 3) points -> (N,) bool."""
    return np.all((p >= np.asarray(lo)) & (p <= np.asarray(hi)), axis=1)


def manifold_to_trimesh(solid: manifold3d.Manifold, label: str) -> trimesh.Trimesh:
    """Convert a manifold3d solid to a trimesh and check it is a watertight, positive volume."""
    mesh64 = solid.to_mesh64()
    vertices = np.asarray(mesh64.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh64.tri_verts, dtype=np.int64)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    if not (mesh.is_watertight and mesh.is_volume):
        # A builder bug, not a user error: the parameters passed validation.
        raise RuntimeError(f"mesh of {label} is not a watertight volume (manifold status {solid.status()})")
    return mesh


def box_corners(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box [lo, hi]."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
