"""Mugs: a tapered cup (frustum minus a frustum cavity) with a torus handle pointing to +x."""

from __future__ import annotations

import dataclasses
import math

import manifold3d
import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.family import Family, relative_difference
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.primitives import CUT_EPS, in_torus_z, m_frustum, m_torus_z
from nodtamp.shapes.validation import check_positive, require

# Elevation of the handle grasp on the handle's outer arc, above the horizontal through the torus centre.
HANDLE_GRASP_ELEVATION_DEG = 35.0
# The rim grasp TCP sits this far below the rim, so the fingertips pinch the wall, not the rim edge.
RIM_GRASP_DEPTH = 0.012
# Sampled handles keep this gap to the mug's bottom and rim.
HANDLE_MARGIN = 0.005
# Flattest handle a sample may get when a large handle is squeezed to fit a short mug.
HANDLE_MIN_SCALE = 0.75


@dataclasses.dataclass(frozen=True)
class Mug(ShapeInstance):
    """A mug in its object frame: z up, base on z = 0, body axis on x = y = 0, handle towards +x.

    Body: frustum z in [0, height] with outer radius ``bottom_radius`` -> ``top_radius``, minus a cavity
    frustum from z = ``wall`` (the bottom is as thick as the wall) whose radius is the outer radius minus
    ``wall`` at every height. Handle: torus with major radius ``handle_radius`` and bar (minor) radius
    ``handle_bar_radius`` in the x-z plane (ring axis = mug y), scaled vertically by ``handle_scale``,
    centred at height ``handle_height_frac * height`` and at x = outer radius there +
    ``handle_offset_frac * handle_radius``. Mug = (body + handle) - cavity. All lengths in metres.
    """

    category = "mug"

    bottom_radius: float
    top_radius: float
    height: float
    wall: float
    handle_radius: float
    handle_bar_radius: float
    handle_scale: float = 1.0
    handle_height_frac: float = 0.5
    handle_offset_frac: float = 0.6

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        require(
            self.top_radius >= self.bottom_radius,
            f"{cls}.top_radius",
            self.top_radius,
            f">= bottom_radius = {self.bottom_radius} (mugs widen upwards)",
        )
        require(
            2 * self.wall < self.bottom_radius and 2 * self.wall < self.height,
            f"{cls}.wall",
            self.wall,
            f"< bottom_radius / 2 = {self.bottom_radius / 2} and < height / 2 = {self.height / 2}",
        )
        require(
            self.handle_bar_radius < self.handle_radius,
            f"{cls}.handle_bar_radius",
            self.handle_bar_radius,
            f"< handle_radius = {self.handle_radius}",
        )
        require(
            0 < self.handle_height_frac < 1, f"{cls}.handle_height_frac", self.handle_height_frac, "in (0, 1)"
        )
        zc, half = self.handle_centre[2], self.handle_half_height
        require(
            zc - half >= 0 and zc + half <= self.height,
            f"{cls} handle z-range",
            f"[{zc - half:.4f}, {zc + half:.4f}]",
            f"within the body's z-range [0, {self.height}]",
        )

    # --- derived geometry ---------------------------------------------------------------------------------

    def outer_radius(self, z: np.ndarray | float) -> np.ndarray | float:
        """Outer body radius at height z (metres); linear in z, extrapolated outside [0, height]."""
        return self.bottom_radius + (self.top_radius - self.bottom_radius) * np.asarray(z) / self.height

    @property
    def handle_centre(self) -> np.ndarray:
        """(3,) centre of the handle torus in the object frame (metres)."""
        zc = self.handle_height_frac * self.height
        xc = float(self.outer_radius(zc)) + self.handle_offset_frac * self.handle_radius
        return np.array([xc, 0.0, zc])

    @property
    def handle_half_height(self) -> float:
        """Half of the handle's vertical extent (metres)."""
        return self.handle_scale * (self.handle_radius + self.handle_bar_radius)

    @property
    def handle_reach(self) -> float:
        """Largest distance of any point of the mug from its axis (the handle's outer edge), metres."""
        return float(self.handle_centre[0] + self.handle_radius + self.handle_bar_radius)

    @property
    def max_radius(self) -> float:
        """Radius of the smallest vertical cylinder about the mug axis containing the mug (metres)."""
        return max(self.handle_reach, self.top_radius)

    @property
    def handle_point(self) -> np.ndarray:
        """(3,) handle grasp point: on the handle's centre line, outer arc, 35 deg above horizontal."""
        theta = math.radians(HANDLE_GRASP_ELEVATION_DEG)
        offset = np.array([math.cos(theta), 0.0, self.handle_scale * math.sin(theta)]) * self.handle_radius
        return self.handle_centre + offset

    # --- geometry -----------------------------------------------------------------------------------------

    def _solid(self) -> manifold3d.Manifold:
        h, w = self.height, self.wall
        body = m_frustum(0.0, h, self.bottom_radius, self.top_radius)
        top = h + CUT_EPS
        cavity = m_frustum(w, top, float(self.outer_radius(w)) - w, float(self.outer_radius(top)) - w)
        handle = (
            m_torus_z(self.handle_radius, self.handle_bar_radius)
            .rotate((90.0, 0.0, 0.0))  # ring from the x-y into the x-z plane (ring axis along y)
            .scale((1.0, 1.0, self.handle_scale))
            .translate(tuple(self.handle_centre))
        )
        # Cavity last: the torus's inner arc runs through the wall, and nothing may stick into the cup.
        return (body + handle) - cavity

    def _inside(self, p: np.ndarray) -> np.ndarray:
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        rho = np.sqrt(x * x + y * y)
        r_out = self.outer_radius(z)
        body = (z >= 0.0) & (z <= self.height) & (rho <= r_out)
        # No upper bound needed: above the rim neither the body nor the handle has material.
        cavity = (z > self.wall) & (rho < r_out - self.wall)
        c = self.handle_centre
        # The torus's ring lies in the x-z plane: its "axis" coordinate is y; z is unscaled first.
        handle = in_torus_z(
            x - c[0], (z - c[2]) / self.handle_scale, y, self.handle_radius, self.handle_bar_radius
        )
        return (body | handle) & ~cavity

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``handle_grasp``: TCP on the handle centre line (inside the bar) at 35 deg elevation on the outer
          arc; approach z-axis towards the torus centre (-x and down), closing y-axis = mug +y (across the
          bar).
        * ``rim_grasp``: TCP in the middle of the wall, opposite the handle (-x side), 12 mm below the rim;
          approach = mug -z (top-down), closing y-axis = mug +x (across the wall).
        * ``bottom``: identity at the origin (centre of the base).
        """
        handle_point = self.handle_point
        z_rim = self.height - RIM_GRASP_DEPTH
        # Mid-wall at the grasp height (the taper moves the wall inwards slightly below the rim).
        x_rim = -(float(self.outer_radius(z_rim)) - self.wall / 2)
        return {
            "handle_grasp": grasp_pose(handle_point, self.handle_centre - handle_point, (0.0, 1.0, 0.0)),
            "rim_grasp": grasp_pose((x_rim, 0.0, z_rim), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0)),
            "bottom": pose((0.0, 0.0, 0.0)),
        }


# ----------------------------------------------------------------------------------------------------------


def sample_mug(
    rng: np.random.Generator, name: str | None = None, height_range: tuple[float, float] = (0.06, 0.11)
) -> Mug:
    """A random mug (see ``MugFamily`` for the ranges) with its height drawn from ``height_range`` (m)."""
    height = rng.uniform(*height_range)
    bottom_radius = rng.uniform(0.03, 0.045)
    top_radius = bottom_radius * (1.0 + rng.uniform(0.0, 0.25))
    wall = rng.uniform(0.003, 0.006)
    bar = rng.uniform(0.004, 0.007)
    frac = rng.uniform(0.45, 0.55)
    radius = rng.uniform(0.02, 0.035)
    scale = rng.uniform(0.85, 1.25)
    offset = rng.uniform(0.55, 0.7)
    # Fit the handle into the body's height: flatten it first, then shrink it if that is not enough.
    half_room = min(frac, 1.0 - frac) * height - HANDLE_MARGIN
    if scale * (radius + bar) > half_room:
        scale = half_room / (radius + bar)
        if scale < HANDLE_MIN_SCALE:
            scale = HANDLE_MIN_SCALE
            radius = half_room / HANDLE_MIN_SCALE - bar
    # Keep the torus's inner arc (and its bar) buried in the body, so no bump shows beside the handle hole.
    offset = min(offset, 1.0 - (bar + 0.001) / radius)
    return Mug(
        bottom_radius=bottom_radius,
        top_radius=top_radius,
        height=height,
        wall=wall,
        handle_radius=radius,
        handle_bar_radius=bar,
        handle_scale=scale,
        handle_height_frac=frac,
        handle_offset_frac=offset,
        name=name or "",
    )


def visibly_different(a: Mug, b: Mug) -> bool:
    """True if height or a body radius differs by >= 10 %, or handle size (radius or height) by >= 20 %."""
    if relative_difference(a, b, ("height", "bottom_radius", "top_radius")) >= 0.10:
        return True
    if relative_difference(a, b, ("handle_radius",)) >= 0.20:
        return True
    ha, hb = a.handle_half_height, b.handle_half_height
    return abs(ha - hb) / max(ha, hb) >= 0.20


# Out-of-distribution mugs (MugFamily.ood_instances): a name and the parameters drawn outside the training
# ranges above (metres; handle_scale unitless).
OOD_VARIANTS: tuple[tuple[str, dict[str, tuple[float, float]]], ...] = (
    ("taller", {"height": (0.12, 0.14)}),
    ("taller_wide_handle", {"height": (0.12, 0.14), "handle_radius": (0.036, 0.040)}),
    ("wider", {"bottom_radius": (0.047, 0.052), "top_radius": (0.053, 0.058)}),
    ("wider_short", {"bottom_radius": (0.047, 0.052), "top_radius": (0.053, 0.058), "height": (0.07, 0.08)}),
    ("thick_handle", {"handle_bar_radius": (0.008, 0.0095)}),
    ("thin_handle", {"handle_bar_radius": (0.0028, 0.0035)}),
    ("thin_wall", {"wall": (0.0022, 0.0027)}),
    ("thick_wall", {"wall": (0.0065, 0.0075)}),
    ("tall_handle", {"handle_scale": (1.3, 1.4), "height": (0.1, 0.11)}),
)


class MugFamily(Family):
    """Mugs: height 0.06-0.11 m, bottom radius 0.03-0.045 m, taper 0-25 %, wall 3-6 mm, handle radius
    0.02-0.035 m (shrunk to fit short mugs), bar radius 4-7 mm.

    ``test_instances()`` are 9 held-out mugs with heights stratified over [0.06, 0.11] m, each visibly
    different from the demo mug (see ``visibly_different``) and >= 5 % different in some parameter from
    every training mug.
    """

    category = "mug"
    train_seed = 1001
    test_seed = 2001

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Mug:
        return sample_mug(rng, name)

    def demo_instance(self) -> Mug:
        return Mug(
            bottom_radius=0.038,
            top_radius=0.040,
            height=0.085,
            wall=0.004,
            handle_radius=0.026,
            handle_bar_radius=0.0055,
            handle_scale=1.0,
            handle_height_frac=0.5,
            handle_offset_frac=0.6,
            name="mug_demo",
        )

    def ood_instances(self) -> list[Mug]:
        """9 fixed mugs with a parameter outside the training ranges (the generalisation the ranges do not
        cover): ``OOD_VARIANTS`` in order, each a mug drawn from the family with that parameter replaced."""
        rng = np.random.default_rng(self.test_seed + 1)
        out: list[Mug] = []
        for i, (kind, changes) in enumerate(OOD_VARIANTS):
            for _ in range(10_000):
                base = sample_mug(rng, f"mug_ood_{i:02d}_{kind}")
                params = {**base.params(), **{k: float(rng.uniform(*v)) for k, v in changes.items()}}
                try:
                    out.append(Mug(**params, name=base.name))
                    break
                except InvalidInputError:  # the replaced parameter does not fit this body: draw another
                    continue
            else:  # pragma: no cover - only if OOD_VARIANTS is edited inconsistently
                raise RuntimeError(f"no valid {kind} mug")
        return out

    def _build_test(self) -> list[ShapeInstance]:
        rng = np.random.default_rng(self.test_seed)
        demo, train = self.demo_instance(), self.train_instances()
        edges = np.linspace(0.06, 0.11, self.n_test + 1)
        test: list[ShapeInstance] = []
        # One mug per height stratum, so the held-out set spans short (~6 cm) to tall (~11 cm) mugs.
        for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            for _ in range(10_000):
                mug = sample_mug(rng, f"mug_test_{i:02d}", (float(lo), float(hi)))
                if visibly_different(mug, demo) and self._is_held_out(mug, train):
                    test.append(mug)
                    break
            else:  # pragma: no cover - only if the ranges above are edited inconsistently
                raise RuntimeError(f"no held-out mug found in height stratum [{lo:.3f}, {hi:.3f}] m")
        return test
