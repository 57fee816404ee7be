"""ToolHang parts (after robomimic's ToolHang task): a stand with a hole, an L-shaped frame whose peg goes
into the hole and whose hook arm carries the tool, and a tool (ring + flat handle bar) hung on the hook.

Parts of one set are mutually consistent: ``stand.hole_radius = frame.peg_radius + 0.005`` and
``tool.ring_inner_radius >= frame.arm_radius + 0.008``. Use ``toolhang_set`` to get such a triple.
"""

from __future__ import annotations

import dataclasses
import functools

import manifold3d
import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.shapes.base import (
    CIRCULAR_SEGMENTS,
    CUT_EPS,
    Family,
    ShapeInstance,
    box_corners,
    check_positive,
    grasp_pose,
    in_box,
    in_torus_z,
    m_box,
    m_frustum,
    m_torus_z,
    pose,
    relative_difference,
    require,
)

HOLE_CLEARANCE = 0.005  # stand hole radius - frame peg radius
RING_CLEARANCE = 0.008  # minimum tool ring inner radius - frame arm radius
# The arm's top stays this far below the peg's top: a cylinder tangent to the peg's top face would hand
# the boolean kernel a degenerate (tangent) contact.
ARM_DROP = 0.001
# The tip is thinner than the arm so its base disk lies strictly inside the arm (no tangent contact).
TIP_RADIUS_FRAC = 0.8
RING_SECTORS = 20  # torus sectors in the tool's exact collision decomposition
TUBE_POINTS = 8  # vertices of each sector's tube cross-section


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """Points of a circumscribed n-gon prism around the segment p0-p1 (its hull contains the cylinder)."""
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)  # circumscribed: the prism contains the cylinder
    ring = (radius / np.cos(np.pi / n)) * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
    return np.concatenate([p0 + ring, p1 + ring])
FRAME_GRASP_HEIGHT_FRAC = 0.6
HOOK_POINT_FRAC = 0.7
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


@dataclasses.dataclass(frozen=True)
class HangFrame(ShapeInstance):
    """L-shaped hanger: vertical peg, horizontal hook arm along +x at the top, small upward tip at its end.

    Object frame: the peg's bottom end at the origin, peg along +z (radius ``peg_radius``, length
    ``peg_length``). Arm: cylinder of radius ``arm_radius`` along +x from x = 0 to ``arm_length``, its axis
    at z = ``arm_z``. Tip: vertical cylinder of radius 0.8 * ``arm_radius`` centred at x = arm_length -
    arm_radius, rising ``tip_height`` above the arm axis. Lengths in metres.
    """

    category = "frame"

    peg_radius: float
    peg_length: float
    arm_radius: float
    arm_length: float
    tip_height: float

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        require(
            self.arm_radius < self.peg_radius,
            f"{cls}.arm_radius",
            self.arm_radius,
            f"< peg_radius = {self.peg_radius} (arm end buried in the peg)",
        )
        require(
            self.arm_length > self.peg_radius + 2 * self.arm_radius,
            f"{cls}.arm_length",
            self.arm_length,
            f"> peg_radius + 2 * arm_radius = {self.peg_radius + 2 * self.arm_radius}",
        )
        require(
            self.tip_height > self.arm_radius,
            f"{cls}.tip_height",
            self.tip_height,
            f"> arm_radius = {self.arm_radius} (tip must rise above the arm)",
        )
        require(
            self.peg_length > 2 * self.arm_radius + ARM_DROP,
            f"{cls}.peg_length",
            self.peg_length,
            f"> 2 * arm_radius + {ARM_DROP}",
        )

    @property
    def arm_z(self) -> float:
        """Height of the hook arm's axis (metres)."""
        return self.peg_length - self.arm_radius - ARM_DROP

    @property
    def tip_x(self) -> float:
        """x of the tip's axis (metres)."""
        return self.arm_length - self.arm_radius

    def _solid(self) -> manifold3d.Manifold:
        ra = self.arm_radius
        peg = m_frustum(0.0, self.peg_length, self.peg_radius, self.peg_radius)
        arm = (
            manifold3d.Manifold.cylinder(self.arm_length, ra, ra, CIRCULAR_SEGMENTS)
            .rotate((0.0, 90.0, 0.0))  # +z axis -> +x axis
            .translate((0.0, 0.0, self.arm_z))
        )
        r_tip = TIP_RADIUS_FRAC * ra
        tip = m_frustum(self.arm_z, self.arm_z + self.tip_height, r_tip, r_tip).translate(
            (self.tip_x, 0.0, 0.0)
        )
        return peg + arm + tip

    def _inside(self, p: np.ndarray) -> np.ndarray:
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        peg = (x * x + y * y <= self.peg_radius**2) & (z >= 0.0) & (z <= self.peg_length)
        dz = z - self.arm_z
        arm = (y * y + dz * dz <= self.arm_radius**2) & (x >= 0.0) & (x <= self.arm_length)
        dx = x - self.tip_x
        tip = (
            (dx * dx + y * y <= (TIP_RADIUS_FRAC * self.arm_radius) ** 2)
            & (dz >= 0.0)
            & (dz <= self.tip_height)
        )
        return peg | arm | tip

    def _convex_parts(self) -> list[np.ndarray]:
        """Peg, hook arm and tip as three circumscribed prisms: VHACD's hulls bulged ~1 mm, a large
        share of the 2-3 mm the tool's ring has around the hook's tip."""
        z = self.arm_z
        return [
            _cylinder(np.zeros(3), np.array([0.0, 0.0, self.peg_length]), self.peg_radius),
            _cylinder(np.array([0.0, 0.0, z]), np.array([self.arm_length, 0.0, z]), self.arm_radius),
            _cylinder(
                np.array([self.tip_x, 0.0, z]),
                np.array([self.tip_x, 0.0, z + self.tip_height]),
                TIP_RADIUS_FRAC * self.arm_radius,
            ),
        ]

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``peg_tip``: the peg's bottom end (origin); z-axis = -z (insertion direction), x = +x, y = -y.
        * ``grasp``: side grasp of the peg at 60 % of its length; approach z-axis = +y (from the -y side,
          clear of the arm), closing y-axis = +x (across the peg), x-axis = +z (finger pads along the peg).
        * ``hook``: point on the arm's axis 70 % along it, identity rotation (the arm runs along its x).
        """
        return {
            "peg_tip": grasp_pose((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
            "grasp": grasp_pose(
                (0.0, 0.0, FRAME_GRASP_HEIGHT_FRAC * self.peg_length), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)
            ),
            "hook": pose((HOOK_POINT_FRAC * self.arm_length, 0.0, self.arm_z)),
        }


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


# ----------------------------------------------------------------------------------------------------------

ToolHangSet = tuple[Stand, HangFrame, Tool]
SPLITS = ("train", "test")
N_TRAIN, N_TEST = 24, 9
TRAIN_SEED, TEST_SEED = 1005, 2005


def sample_toolhang(rng: np.random.Generator, names: tuple[str, str, str] | None = None) -> ToolHangSet:
    """A random consistent (stand, frame, tool) triple; ``names`` = (stand, frame, tool) names or defaults.

    Ranges (metres): peg radius 6-8 mm, peg length 0.18-0.24, arm radius 5-6 mm, arm length 0.08-0.12, tip
    0.015-0.025; plate 0.12-0.16 wide, post 0.038-0.045 wide and 0.08-0.1 tall; ring hole = arm radius +
    8-12 mm, ring bar 5-6 mm, handle 0.10-0.14 x 0.018-0.022 x 7 mm-(2 ring bar - 1 mm).
    """
    stand_name, frame_name, tool_name = names or ("", "", "")
    frame = HangFrame(
        peg_radius=rng.uniform(0.006, 0.008),
        peg_length=rng.uniform(0.18, 0.24),
        arm_radius=rng.uniform(0.005, 0.006),
        arm_length=rng.uniform(0.08, 0.12),
        tip_height=rng.uniform(0.015, 0.025),
        name=frame_name,
    )
    stand = Stand(
        plate_width=rng.uniform(0.12, 0.16),
        post_width=rng.uniform(0.038, 0.045),
        post_height=rng.uniform(0.08, 0.10),
        hole_radius=frame.peg_radius + HOLE_CLEARANCE,
        name=stand_name,
    )
    bar = rng.uniform(0.005, 0.006)
    tool = Tool(
        ring_inner_radius=frame.arm_radius + RING_CLEARANCE + rng.uniform(0.0, 0.004),
        ring_bar_radius=bar,
        handle_length=rng.uniform(0.10, 0.14),
        handle_width=rng.uniform(0.018, 0.022),
        handle_thickness=rng.uniform(0.007, 2 * bar - 0.001),
        name=tool_name,
    )
    return stand, frame, tool


def demo_toolhang() -> ToolHangSet:
    """The fixed, mid-sized demo triple (element 0 of the train split)."""
    frame = HangFrame(
        peg_radius=0.007,
        peg_length=0.21,
        arm_radius=0.0055,
        arm_length=0.10,
        tip_height=0.02,
        name="frame_demo",
    )
    stand = Stand(
        plate_width=0.14,
        post_width=0.04,
        post_height=0.09,
        hole_radius=frame.peg_radius + HOLE_CLEARANCE,
        name="stand_demo",
    )
    tool = Tool(
        ring_inner_radius=frame.arm_radius + 0.01,
        ring_bar_radius=0.0055,
        handle_length=0.12,
        handle_width=0.02,
        handle_thickness=0.008,
        name="tool_demo",
    )
    return stand, frame, tool


def _names(split: str, i: int) -> tuple[str, str, str]:
    return (f"stand_{split}_{i:02d}", f"frame_{split}_{i:02d}", f"tool_{split}_{i:02d}")


@functools.cache
def _toolhang_sets(split: str) -> tuple[ToolHangSet, ...]:
    if split == "train":
        rng = np.random.default_rng(TRAIN_SEED)
        return (demo_toolhang(), *(sample_toolhang(rng, _names("train", i)) for i in range(1, N_TRAIN)))
    train = _toolhang_sets("train")
    rng = np.random.default_rng(TEST_SEED)
    test: list[ToolHangSet] = []
    while len(test) < N_TEST:
        candidate = sample_toolhang(rng, _names("test", len(test)))
        # Held out: every part differs by >= 5 % in some parameter from the same part of every train set.
        if all(relative_difference(c, t[k]) >= 0.05 for t in train for k, c in enumerate(candidate)):
            test.append(candidate)
    return tuple(test)


def toolhang_set(source: int | np.random.Generator = 0, split: str = "train") -> ToolHangSet:
    """A consistent (stand, frame, tool) triple.

    ``source`` a numpy Generator: a freshly sampled triple. ``source`` an int: the fixed triple of that
    index in ``split`` ("train": 24 triples, index 0 = demo; "test": 9 held-out triples). The
    Stand/Frame/Tool families' ``train_instances()[i]`` / ``test_instances()[i]`` are the parts of triple i.
    """
    if isinstance(source, np.random.Generator):
        return sample_toolhang(source)
    if split not in SPLITS:
        raise UnknownNameError("split", split, SPLITS)
    if isinstance(source, bool) or not isinstance(source, (int, np.integer)):
        raise InvalidInputError("source", type(source).__name__, "an int index or a numpy.random.Generator")
    sets = _toolhang_sets(split)
    if not 0 <= source < len(sets):
        raise InvalidInputError("source", source, f"an index in [0, {len(sets) - 1}] for split {split!r}")
    return sets[int(source)]


class _ToolHangPartFamily(Family):
    """Family of one ToolHang part; instance i of a split is part ``part`` of ``toolhang_set(i, split)``."""

    part: int = 0

    def sample(self, rng: np.random.Generator, name: str | None = None) -> ShapeInstance:
        instance = sample_toolhang(rng)[self.part]
        return dataclasses.replace(instance, name=name) if name else instance

    def demo_instance(self) -> ShapeInstance:
        return demo_toolhang()[self.part]

    def _build_train(self) -> list[ShapeInstance]:
        return [s[self.part] for s in _toolhang_sets("train")]

    def _build_test(self) -> list[ShapeInstance]:
        return [s[self.part] for s in _toolhang_sets("test")]


class StandFamily(_ToolHangPartFamily):
    """Stands of the ToolHang sets (see ``toolhang_set``)."""

    category = "stand"
    part = 0


class FrameFamily(_ToolHangPartFamily):
    """L-shaped hook frames of the ToolHang sets (see ``toolhang_set``)."""

    category = "frame"
    part = 1


class ToolFamily(_ToolHangPartFamily):
    """Ring tools of the ToolHang sets (see ``toolhang_set``)."""

    category = "tool"
    part = 2
