"""The ToolHang stand: a square base plate and post with a vertical blind hole for the frame's peg."""

from __future__ import annotations

import dataclasses

import manifold3d
import numpy as np

from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.primitives import CUT_EPS, box_corners, in_box, m_box, m_frustum
from nodtamp.shapes.validation import check_positive, require

# Angular sectors of the stand's exact decomposition around the hole; the collision hole is the inscribed
# 24-gon, 0.11 mm narrower than a 13 mm hole.
HOLE_SECTORS = 24


@dataclasses.dataclass(frozen=True)
class Stand(ShapeInstance):
    """Square base plate plus a square post with a vertical blind hole from the top.

    Object frame: z up, plate bottom on z = 0, plate and post centred on x = y = 0. Plate ``plate_width``
    square and ``plate_thickness`` thick; post ``post_width`` square rising ``post_height`` above the plate;
    hole of radius ``hole_radius`` and depth ``hole_depth`` from the post top. Lengths in metres.
    """

    category = "stand"

    plate_width: float
    post_width: float
    post_height: float
    hole_radius: float
    plate_thickness: float = 0.015
    hole_depth: float = 0.06

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        require(
            self.post_width < self.plate_width,
            f"{cls}.post_width",
            self.post_width,
            f"< plate_width = {self.plate_width}",
        )
        max_hole = self.post_width / 2 - 0.004
        require(
            self.hole_radius <= max_hole,
            f"{cls}.hole_radius",
            self.hole_radius,
            f"<= post_width / 2 - 4 mm = {max_hole:.4f} (wall left around the hole)",
        )
        require(
            self.hole_depth < self.post_height,
            f"{cls}.hole_depth",
            self.hole_depth,
            f"< post_height = {self.post_height} (hole floor above the plate)",
        )

    @property
    def top_z(self) -> float:
        """Height of the post top (metres)."""
        return self.plate_thickness + self.post_height

    def _boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        hp, hq = self.plate_width / 2, self.post_width / 2
        return [((-hp, -hp, 0.0), (hp, hp, self.plate_thickness)), ((-hq, -hq, 0.0), (hq, hq, self.top_z))]

    def _solid(self) -> manifold3d.Manifold:
        plate, post = (m_box(*b) for b in self._boxes())
        hole = m_frustum(
            self.top_z - self.hole_depth, self.top_z + CUT_EPS, self.hole_radius, self.hole_radius
        )
        return (plate + post) - hole

    def _inside(self, p: np.ndarray) -> np.ndarray:
        solid = np.zeros(len(p), dtype=bool)
        for box in self._boxes():
            solid |= in_box(p, *box)
        rho2 = p[:, 0] ** 2 + p[:, 1] ** 2
        hole = (rho2 < self.hole_radius**2) & (p[:, 2] > self.top_z - self.hole_depth)
        return solid & ~hole

    def _convex_parts(self) -> list[np.ndarray]:
        # Exact: VHACD fills the blind hole, which would make peg insertion impossible in simulation.
        (plate_lo, plate_hi), (post_lo, post_hi) = self._boxes()
        z_floor = self.top_z - self.hole_depth
        parts = [box_corners(plate_lo, plate_hi), box_corners(post_lo, (post_hi[0], post_hi[1], z_floor))]
        q, r = self.post_width / 2, self.hole_radius
        angles = np.linspace(0.0, 2 * np.pi, HOLE_SECTORS + 1)
        corners = np.array([[q, q], [-q, q], [-q, -q], [q, -q]])
        corner_angles = np.mod(np.arctan2(corners[:, 1], corners[:, 0]), 2 * np.pi)
        for a0, a1 in zip(angles[:-1], angles[1:], strict=True):
            # wedge [a0, a1] of the post's cross-section outside the hole's chord: convex (wedge < 180 deg).
            ring = []
            for a in (a0, a1):
                d = np.array([np.cos(a), np.sin(a)])
                ring += [r * d, q / np.max(np.abs(d)) * d]  # on the hole; on the post's outline
            ring += list(corners[(corner_angles > a0) & (corner_angles < a1)])
            xy = np.array(ring)
            parts.append(np.vstack([np.c_[xy, np.full(len(xy), z)] for z in (z_floor, self.top_z)]))
        return parts

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``hole``: centre of the hole's top opening; z-axis = -z (down into the hole), x-axis = +x,
          y-axis = -y. Matches ``HangFrame`` ``peg_tip``:
          ``T_stand_frame = T_stand_hole @ inv(T_frame_peg_tip)`` puts the peg tip at the hole mouth with
          the hook arm along stand +x; inserting then moves the frame along the hole's z.
        * ``bottom``: identity at the origin.
        """
        return {
            "hole": grasp_pose((0.0, 0.0, self.top_z), (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
            "bottom": pose((0.0, 0.0, 0.0)),
        }
