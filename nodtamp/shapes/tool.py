"""The ToolHang tool: a ring (torus) with a flat handle bar, hung on the frame's hook arm."""

from __future__ import annotations

import dataclasses

import manifold3d
import numpy as np

from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.primitives import in_box, in_torus_z, m_box, m_torus_z
from nodtamp.shapes.validation import check_positive, require

RING_SECTORS = 20  # torus sectors in the tool's exact collision decomposition
TUBE_POINTS = 8  # vertices of each sector's tube cross-section


@dataclasses.dataclass(frozen=True)
class Tool(ShapeInstance):
    """A ring (torus in the x-y plane) with a flat handle bar along +x; rests flat on z = 0.

    Object frame: ring centre on x = y = 0; the ring's mid-plane is z = ``ring_bar_radius`` (its lowest
    point is z = 0). Ring hole radius ``ring_inner_radius``, bar (minor) radius ``ring_bar_radius``. Handle:
    box from x = ring major radius (the tube's centre line) to x + ``handle_length``, ``handle_width`` along
    y, ``handle_thickness`` along z, centred on the ring's mid-plane. Lengths in metres.
    """

    category = "tool"

    ring_inner_radius: float
    ring_bar_radius: float
    handle_length: float
    handle_width: float
    handle_thickness: float

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        # The bar is thinner than the ring tube so the ring is the lowest point and no faces are tangent.
        max_thickness = 2 * self.ring_bar_radius - 0.0005
        require(
            self.handle_thickness <= max_thickness,
            f"{cls}.handle_thickness",
            self.handle_thickness,
            f"<= 2 * ring_bar_radius - 0.5 mm = {max_thickness:.4f}",
        )
        require(
            self.handle_width < 2 * self.ring_major_radius,
            f"{cls}.handle_width",
            self.handle_width,
            f"< ring outer diameter - 2 * ring_bar_radius = {2 * self.ring_major_radius:.4f}",
        )

    @property
    def ring_major_radius(self) -> float:
        """Radius of the ring tube's centre line (metres)."""
        return self.ring_inner_radius + self.ring_bar_radius

    def _handle_box(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        x0, hw, ht, zc = (
            self.ring_major_radius,
            self.handle_width / 2,
            self.handle_thickness / 2,
            self.ring_bar_radius,
        )
        return (x0, -hw, zc - ht), (x0 + self.handle_length, hw, zc + ht)

    def _solid(self) -> manifold3d.Manifold:
        ring = m_torus_z(self.ring_major_radius, self.ring_bar_radius).translate(
            (0.0, 0.0, self.ring_bar_radius)
        )
        return ring + m_box(*self._handle_box())

    def _inside(self, p: np.ndarray) -> np.ndarray:
        ring = in_torus_z(
            p[:, 0], p[:, 1], p[:, 2] - self.ring_bar_radius, self.ring_major_radius, self.ring_bar_radius
        )
        return ring | in_box(p, *self._handle_box())

    def _convex_parts(self) -> list[np.ndarray]:
        """Exact decomposition: 20 convex torus sectors + the handle box. VHACD's 5 hulls filled the
        ring's hole out to ~10 mm from the centre (the hole is >= 13.5 mm), so the ring could never
        pass over the hook's tip. The tube section is an octagon circumscribing the circle with a flat
        face towards the centre, so the hole keeps its radius within the sectors' chord (~0.2 mm)."""
        R, r, zc = self.ring_major_radius, self.ring_bar_radius, self.ring_bar_radius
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
        (lo, hi) = self._handle_box()
        parts.append(
            np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        )
        return parts

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``ring``: ring centre (0, 0, ring_bar_radius), identity rotation (ring axis = z).
        * ``grasp``: top-down TCP at the middle of the handle bar (centre of its cross-section); approach =
          -z, closing y-axis = +y (across the bar's width), x-axis = -x.
        * ``bottom``: identity at the origin.
        """
        mid = (self.ring_major_radius + self.handle_length / 2, 0.0, self.ring_bar_radius)
        return {
            "ring": pose((0.0, 0.0, self.ring_bar_radius)),
            "grasp": grasp_pose(mid, (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
            "bottom": pose((0.0, 0.0, 0.0)),
        }
