"""Bowls: a spherical shell cut flat at the base (z = 0) and at the rim (z = height)."""

from __future__ import annotations

import dataclasses
import math

import manifold3d
import numpy as np

from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.family import Family
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.primitives import CUT_EPS, SPHERE_SEGMENTS, m_box
from nodtamp.shapes.validation import check_positive, require

# The rim grasp TCP sits this far below the rim, so the fingertips pinch the wall.
RIM_GRASP_DEPTH = 0.01
# Exact convex decomposition of the shell: 32 sectors x bands <= 12 mm tall. The hulls are inscribed: their
# flat faces stay within ~0.45 mm (azimuthal chord) + ~0.3 mm (profile chord) of the true surfaces, so objects
# placed in the bowl neither float nor sink noticeably.
COLLISION_SECTORS = 32
COLLISION_BAND = 0.012


@dataclasses.dataclass(frozen=True)
class Bowl(ShapeInstance):
    """A bowl in its object frame: z up, flat base on z = 0, axis on x = y = 0.

    The outer surface is a sphere centred on the axis at ``sphere_centre_z`` (above the rim, so the bowl
    opens upwards) that passes through the base circle (radius ``base_radius`` at z = 0) and the rim circle
    (radius ``rim_radius`` at z = ``height``). The cavity is the concentric sphere of radius
    ``sphere_radius - wall`` above the floor z = ``wall``. Lengths in metres.
    """

    category = "bowl"

    rim_radius: float
    height: float
    base_radius: float
    wall: float

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        require(
            self.base_radius < self.rim_radius,
            f"{cls}.base_radius",
            self.base_radius,
            f"< rim_radius = {self.rim_radius}",
        )
        limit = math.sqrt(self.rim_radius**2 - self.base_radius**2)
        # The sphere centre must lie above the rim, otherwise the rim curls inwards (a vase, not a bowl).
        require(
            self.height < limit,
            f"{cls}.height",
            self.height,
            f"< sqrt(rim_radius^2 - base_radius^2) = {limit:.4f} (rim at or below the sphere's equator)",
        )
        require(2 * self.wall < self.height, f"{cls}.wall", self.wall, f"< height / 2 = {self.height / 2}")

    @property
    def sphere_centre_z(self) -> float:
        """Height of the sphere centre (metres), from |(base_radius, 0 - c)| = |(rim_radius, height - c)|."""
        return (self.rim_radius**2 + self.height**2 - self.base_radius**2) / (2 * self.height)

    @property
    def sphere_radius(self) -> float:
        """Outer sphere radius (metres)."""
        return math.hypot(self.base_radius, self.sphere_centre_z)

    def inner_radius(self, z: float) -> float:
        """Radius of the cavity at height z (metres), for wall <= z <= height."""
        return math.sqrt((self.sphere_radius - self.wall) ** 2 - (z - self.sphere_centre_z) ** 2)

    def outer_radius(self, z: float) -> float:
        """Outer radius at height z (metres), for 0 <= z <= height."""
        return math.sqrt(self.sphere_radius**2 - (z - self.sphere_centre_z) ** 2)

    def nesting_height(self, lower: Bowl, steps: int = 200) -> float:
        """Height (metres) of this bowl's base above ``lower``'s base when it rests coaxially in ``lower``:
        the least lift at which this bowl's outer wall stays inside ``lower``'s cavity at every height they
        share (a wider bowl rests on ``lower``'s rim), found on a ``steps``-level grid (~0.5 mm)."""
        zs = np.linspace(lower.wall, lower.height, steps)
        inner = np.array([lower.inner_radius(z) for z in zs])
        for lift in np.linspace(lower.wall, lower.height, steps):
            z_self = zs - lift
            share = (z_self >= 0.0) & (z_self <= self.height)
            outer = np.array([self.outer_radius(z) for z in z_self[share]])
            if np.all(outer <= inner[share]):
                return float(lift)
        return float(lower.height)

    def _solid(self) -> manifold3d.Manifold:
        c, big_r, w = self.sphere_centre_z, self.sphere_radius, self.wall
        half = big_r + 0.01
        outer = manifold3d.Manifold.sphere(big_r, SPHERE_SEGMENTS).translate((0.0, 0.0, c))
        outer = outer ^ m_box((-half, -half, 0.0), (half, half, self.height))
        inner = manifold3d.Manifold.sphere(big_r - w, SPHERE_SEGMENTS).translate((0.0, 0.0, c))
        inner = inner ^ m_box((-half, -half, w), (half, half, self.height + CUT_EPS))
        return outer - inner

    def _inside(self, p: np.ndarray) -> np.ndarray:
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        d2 = x * x + y * y + (z - self.sphere_centre_z) ** 2
        outer = (z >= 0.0) & (z <= self.height) & (d2 <= self.sphere_radius**2)
        cavity = (z > self.wall) & (d2 < (self.sphere_radius - self.wall) ** 2)
        return outer & ~cavity

    def _convex_parts(self) -> list[np.ndarray]:
        # Exact sectors rather than VHACD, which takes > 10 s on this thin shell.
        angles = np.linspace(0.0, 2 * np.pi, COLLISION_SECTORS + 1)
        circle = np.c_[np.cos(angles[:-1]), np.sin(angles[:-1])]
        floor = np.vstack(
            [np.c_[self.outer_radius(z) * circle, np.full(len(circle), z)] for z in (0.0, self.wall)]
        )
        parts = [floor]
        n_bands = max(1, math.ceil((self.height - self.wall) / COLLISION_BAND))
        levels = np.linspace(self.wall, self.height, n_bands + 1)
        for z0, z1 in zip(levels[:-1], levels[1:], strict=True):
            radii = [(self.outer_radius(z), z) for z in (z0, z1)] + [
                (self.inner_radius(z), z) for z in (z0, z1)
            ]
            for a0, a1 in zip(angles[:-1], angles[1:], strict=True):
                parts.append(
                    np.array([[r * np.cos(a), r * np.sin(a), z] for r, z in radii for a in (a0, a1)])
                )
        return parts

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``rim_grasp``: TCP mid-wall on the -x side, 1 cm below the rim; approach = bowl -z (top-down),
          closing y-axis = bowl +x (across the wall).
        * ``bottom``: identity at the origin.
        * ``interior``: centre of the cavity floor (0, 0, wall), identity rotation.
        """
        z_rim = self.height - RIM_GRASP_DEPTH
        x_rim = -(self.outer_radius(z_rim) + self.inner_radius(z_rim)) / 2
        return {
            "rim_grasp": grasp_pose((x_rim, 0.0, z_rim), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0)),
            "bottom": pose((0.0, 0.0, 0.0)),
            "interior": pose((0.0, 0.0, self.wall)),
        }


class BowlFamily(Family):
    """Bowls: rim radius 0.06-0.09 m, height 0.04-0.07 m, base radius 35-50 % of the rim, wall 3-5 mm."""

    category = "bowl"
    train_seed = 1002
    test_seed = 2002

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Bowl:
        rim = rng.uniform(0.06, 0.09)
        base = rim * rng.uniform(0.35, 0.5)
        # 0.95 keeps the sphere centre clearly above the rim (no degenerate cut at the equator).
        h_max = min(0.07, 0.95 * math.sqrt(rim**2 - base**2))
        height = rng.uniform(0.04, h_max)
        return Bowl(rim, height, base, rng.uniform(0.003, 0.005), name=name or "")

    def demo_instance(self) -> Bowl:
        return Bowl(rim_radius=0.075, height=0.055, base_radius=0.032, wall=0.004, name="bowl_demo")
