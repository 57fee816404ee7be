"""The benchmark task base: reset ranges, seeded layouts in the robot's reach, goal checks, backends.

A task places its objects by drawing (x, y, yaw) for each from its :class:`PlacementRange` with a
``numpy`` Generator seeded by the scene seed, rejecting layouts where footprints overlap or where a grasp
or placement the task needs is out of the Panda's reach (checked with IK on the ground-truth semantic
frames, as a benchmark designer would; planners never see those frames). Trial ``i`` of an evaluation
uses the held-out test instances ``test_instances()[i % 9]``. The scene's ``meta["layout_rejections"]``
counts the drawn layouts and those each check rejected (:mod:`nodtamp.tasks.layout`); a seed with no
layout in :data:`MAX_LAYOUT_TRIES` tries raises a ``LayoutError`` naming the objects that could not be
placed.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import make_pose, rot_z
from nodtamp.shapes import ShapeInstance
from nodtamp.tasks import predicates as pred
from nodtamp.tasks.layout import (
    LayoutTally,
    TrackedPlacements,
    checks_approach,
    current_filter,
    note_check,
    tallying,
)
from nodtamp.tasks.scene import ObjectPlacement, Scene

__all__ = [
    "PlacementRange",
    "Task",
    "check_scene_goal",
    "hand_clear_of_box",
    "make_scene_backend",
    "reachable",
]

MAX_LAYOUT_TRIES = 1000
FOOTPRINT_GAP_M = 0.03


@dataclass(frozen=True)
class PlacementRange:
    """Uniform reset range of one object: ``x``, ``y`` (metres, world frame, table top z = 0) and ``yaw``
    (radians about world z, applied to the object's resting orientation) intervals."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float]

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return float(rng.uniform(*self.x)), float(rng.uniform(*self.y)), float(rng.uniform(*self.yaw))

    def to_dict(self) -> dict[str, list[float]]:
        return {"x": list(self.x), "y": list(self.y), "yaw": list(self.yaw)}


# Layouts must be reachable with every joint this far inside its limits, so executing them never has
# to crawl along a joint limit (where the arm's IK branches meet).
REACH_JOINT_MARGIN_RAD = 0.1


def reachable(
    poses: Sequence[np.ndarray], n_random: int = 10, joint_margin_rad: float = REACH_JOINT_MARGIN_RAD
) -> bool:
    """Every TCP pose (4, 4) has an IK solution with the joints ``joint_margin_rad`` inside their limits
    (multi-start, seed 0)."""
    from nodtamp.sim.kinematics import HOME_JOINTS, JOINT_LOWER, JOINT_UPPER, PandaKinematics

    kin = PandaKinematics(lower=JOINT_LOWER + joint_margin_rad, upper=JOINT_UPPER - joint_margin_rad)
    ok = all(kin.ik(T, HOME_JOINTS, n_random=n_random, rng=np.random.default_rng(0)).success for T in poses)
    return note_check("reach", ok)


# The Panda hand (palm and fingers) as a box in the TCP frame (z = approach, y = finger closing axis),
# metres: a conservative hull of panda_hand and both open fingers.
HAND_BOX_TCP = ((-0.035, -0.11, -0.12), (0.035, 0.11, 0.01))


def hand_clear_of_box(
    T_world_ees: Sequence[np.ndarray],
    T_world_box: np.ndarray,
    box: tuple[Sequence[float], Sequence[float]],
    margin: float = 0.01,
) -> bool:
    """No TCP pose (4, 4) of ``T_world_ees`` puts the hand box (:data:`HAND_BOX_TCP`) within ``margin``
    metres of the box ``(lower, upper)`` given in the frame ``T_world_box`` (4, 4). A layout whose
    demonstrated grasp approach runs into a fixture is not solvable by replaying that approach; the
    benchmark designer rejects it the way it rejects unreachable ones. Under ``LayoutFilter.REACH``
    (``nodtamp.tasks.layout``) the check is waived: always True, and nothing is tallied."""
    if not checks_approach():
        return True
    lo_h, hi_h = (np.asarray(v, dtype=float) for v in HAND_BOX_TCP)
    axes = [np.linspace(a, b, n) for a, b, n in zip(lo_h, hi_h, (3, 7, 5), strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    lo = np.asarray(box[0], dtype=float) - margin
    hi = np.asarray(box[1], dtype=float) + margin
    T_box_world = np.linalg.inv(np.asarray(T_world_box, dtype=float))
    for T in T_world_ees:
        T_box_ee = T_box_world @ np.asarray(T, dtype=float)
        pts = grid @ T_box_ee[:3, :3].T + T_box_ee[:3, 3]
        if np.any(np.all((pts > lo) & (pts < hi), axis=1)):
            return note_check("approach", False)
    return note_check("approach", True)


def offset_along_approach(T_world_grasp: np.ndarray, distance: float) -> np.ndarray:
    """The grasp pose moved ``distance`` metres back along its approach (-z) axis (a pre-grasp)."""
    T = np.array(T_world_grasp, dtype=float)
    T[:3, 3] -= distance * T[:3, 2]
    return T


class Task(ABC):
    """A benchmark task. Subclasses set ``name``, ``roles`` (object name -> category), ``reset_ranges``
    (object name -> range) and implement ``default_instances`` / ``test_instances`` / ``goal`` /
    ``_feasible``."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    roles: ClassVar[dict[str, str]] = {}
    reset_ranges: ClassVar[dict[str, PlacementRange]] = {}
    # Order in which objects are placed (fixtures first, they are the largest).
    placement_order: ClassVar[tuple[str, ...]] = ()
    # role -> roles whose instance must be rebuilt when that role's instance is given (see make_scene).
    dependents: ClassVar[dict[str, tuple[str, ...]]] = {}

    # ----------------------------------------------------------------------------------------- instances

    @abstractmethod
    def demo_instances(self) -> dict[str, ShapeInstance]:
        """Object name -> the demo instance (the ones the demonstrations use)."""

    @abstractmethod
    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        """Held-out instance sets; trial i uses element i % len."""

    def complete_instances(self, given: Mapping[str, ShapeInstance]) -> dict[str, ShapeInstance]:
        """Fill roles missing from ``given`` (e.g. a cabinet made for the given mug); default: error."""
        missing = [r for r in self.roles if r not in given]
        if missing:
            raise InvalidInputError(
                "instances", sorted(given), f"instances for every role {sorted(self.roles)}"
            )
        return dict(given)

    @abstractmethod
    def goal(self) -> tuple[tuple[str, ...], ...]:
        """Goal atoms over the role names."""

    def resting_pose(self, name: str, instance: ShapeInstance) -> np.ndarray:
        """``T_table_obj`` (4, 4) of the object's resting orientation before the yaw (default: upright)."""
        return np.eye(4)

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        """Task-specific reachability of the needed grasps/placements (default: always)."""
        return True

    # ----------------------------------------------------------------------------------------- scenes

    def make_scene(self, seed: int, split: str = "test", **instances: ShapeInstance) -> Scene:
        """A seeded layout. ``instances`` override roles by name (e.g. ``mug=...``); the rest come from
        ``split``: ``"test"`` (held-out set ``seed % 9``) or ``"demo"`` (the demo instances)."""
        unknown = [k for k in instances if k not in self.roles]
        if unknown:
            raise UnknownNameError(f"{self.name} object role", unknown[0], self.roles)
        if split == "test":
            sets = self.test_instances()
            base = dict(sets[int(seed) % len(sets)])
        elif split == "demo":
            base = self.demo_instances()
        else:
            raise UnknownNameError("split", split, ["demo", "test"])
        # Given instances win; roles that must match them (a cabinet sized for the mug) are rebuilt.
        merged = dict(base)
        for role in instances:
            for dependent in self.dependents.get(role, ()):
                merged.pop(dependent, None)
        merged.update(instances)
        chosen = self.complete_instances(merged)
        for role, inst in chosen.items():
            if inst.category != self.roles[role]:
                raise InvalidInputError(role, f"a {inst.category}", f"a {self.roles[role]} instance")
        rng = np.random.default_rng(seed)
        order = self.placement_order or tuple(self.roles)
        with tallying() as tally:
            for _ in range(MAX_LAYOUT_TRIES):
                tally.begin()
                poses = self._sample_layout(rng, chosen, order, tally)
                if poses is None:
                    continue
                if not self._feasible(TrackedPlacements(poses, tally), chosen):
                    tally.rejected()
                    continue
                objects = tuple(ObjectPlacement(n, chosen[n], poses[n]) for n in self.roles)
                return Scene(
                    self.name,
                    int(seed),
                    objects,
                    self.goal(),
                    meta={
                        "split": split,
                        "reset_ranges": {k: v.to_dict() for k, v in self.reset_ranges.items()},
                        "layout_rejections": tally.summary(),
                        "layout_filter": current_filter().value,
                    },
                )
        raise tally.error(
            self.name,
            int(seed),
            "widen or move the x / y / yaw ranges of those objects (receptacles at x 0.56-0.73 m, |y| 0.14-0.30 m, "
            "a cabinet to a side; mugs at x 0.30-0.52 m) or check fewer atoms for reach",
        )

    def _sample_layout(
        self,
        rng: np.random.Generator,
        instances: Mapping[str, ShapeInstance],
        order: Sequence[str],
        tally: LayoutTally | None = None,
    ) -> dict[str, np.ndarray] | None:
        """One draw of (x, y, yaw) per object in ``order``, or None (told to ``tally``) at the first object
        whose footprint comes within :data:`FOOTPRINT_GAP_M` of an object placed before it (the objects
        after it are not drawn)."""
        poses: dict[str, np.ndarray] = {}
        circles: list[tuple[np.ndarray, float, str]] = []
        for name in order:
            inst = instances[name]
            x, y, yaw = self.reset_ranges[name].sample(rng)
            T = make_pose(rot_z(yaw), [x, y, 0.0]) @ self.resting_pose(name, inst)
            mine = _footprint(inst, T)
            hit = next(
                (
                    owner
                    for centre, radius in mine
                    for c, r, owner in circles
                    if np.linalg.norm(centre - c) < radius + r + FOOTPRINT_GAP_M
                ),
                None,
            )
            if hit is not None:
                if tally is not None:
                    tally.footprint(name, hit)
                return None
            circles.extend((c, r, name) for c, r in mine)
            poses[name] = T
        return poses

    # ----------------------------------------------------------------------------------------- success

    def check_success(self, world: Any, robot: Any, scene: Scene) -> tuple[bool, dict[str, Any]]:
        """Evaluate every goal atom of ``scene`` in ``world``; returns (all hold, per-atom details)."""
        return check_scene_goal(world, robot, scene)

    def make_backend(
        self,
        scene: Scene,
        *,
        gui: bool = False,
        cameras: Any = None,
        settle_s: float = 1.0,
        mesh_cache_dir: Any = None,
    ) -> Any:
        """A ``PyBulletBackend`` with the scene loaded and settled, judging the scene's goal."""
        return make_scene_backend(
            scene, gui=gui, cameras=cameras, settle_s=settle_s, mesh_cache_dir=mesh_cache_dir
        )


def check_scene_goal(world: Any, robot: Any, scene: Scene) -> tuple[bool, dict[str, Any]]:
    """Evaluate every goal atom of ``scene`` in ``world``; returns (all hold, per-atom details)."""
    details: dict[str, Any] = {}
    ok = True
    for atom in scene.goal:
        holds, d = evaluate_atom(world, robot, atom)
        details[" ".join(atom)] = {"holds": holds, **d}
        ok &= holds
    return bool(ok), details


def make_scene_backend(
    scene: Scene, *, gui: bool = False, cameras: Any = None, settle_s: float = 1.0, mesh_cache_dir: Any = None,
    grasp_mode: str = "constraint",
) -> Any:
    """A ``PyBulletBackend`` (new world, Panda at the origin) with ``scene`` loaded and settled, whose
    ``execute`` judges the scene's goal after ``settle_s`` seconds; ``grasp_mode``: ``constraint`` (finger
    friction plus the bounded fixed-constraint aid) or ``friction`` (fingers alone), see
    ``nodtamp.sim.grasp``."""
    from nodtamp.sim import GoalReport, PyBulletBackend, World

    world = World(gui=gui, mesh_cache_dir=mesh_cache_dir)
    try:
        scene.build(world)
    except Exception:
        world.close()
        raise

    def goal(backend: Any) -> GoalReport:
        ok, details = check_scene_goal(backend.world, backend.robot, scene)
        failed = [k for k, v in details.items() if not v["holds"]]
        return GoalReport(ok, details, "goal reached" if ok else f"goal not reached: {failed}")

    return PyBulletBackend(world, cameras=cameras, goal=goal, settle_s=settle_s, grasp_mode=grasp_mode)


def _footprint(instance: ShapeInstance, T_world_obj: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Circles (centre (2,), radius) covering the object's table footprint: one around it, shrunk to
    0.85 of its corner radius; a cabinet, the one long box (depth 1.5 x its width), is split along its
    depth into ``ceil(2 * depth / width)`` such circles -- one circle around it rejected 148 of 150
    TableClearHard layouts for the largest mug's cabinet. (Splitting the other objects too would redraw
    every existing layout.)"""
    lo, hi = (np.asarray(v, dtype=float) for v in instance.bounds)
    n = int(math.ceil(2 * (hi[0] - lo[0]) / (hi[1] - lo[1]) - 1e-9)) if instance.category == "cabinet" else 1
    out = []
    for k in range(n):
        x0 = lo[0] + (hi[0] - lo[0]) * k / n
        x1 = lo[0] + (hi[0] - lo[0]) * (k + 1) / n
        corners = np.array([[x, y, z] for x in (x0, x1) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        w = corners @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
        centre = w[:, :2].mean(axis=0)
        out.append((centre, float(np.linalg.norm(w[:, :2] - centre, axis=1).max()) * 0.85))
    return out


PredicateFn = Callable[..., tuple[bool, dict[str, Any]]]


def evaluate_atom(world: Any, robot: Any, atom: Sequence[str]) -> tuple[bool, dict[str, Any]]:
    """Dispatch a goal atom to its predicate by relation and object categories."""
    rel, *args = atom
    cats = tuple(world.object(a).category for a in args)
    table: dict[tuple[str, tuple[str, ...]], PredicateFn] = {
        ("in", ("mug", "cabinet")): pred.mug_in_cabinet,
        ("in", ("mug", "bin")): pred.mug_in_bin,
        ("in", ("frame", "stand")): pred.frame_in_stand,
        ("on", ("tool", "frame")): pred.tool_on_hook,
        ("stacked", ("bowl", "bowl")): pred.bowl_stacked,
        ("holding", ("mug",)): pred.mug_lifted,
    }
    fn = table.get((rel, cats))
    if fn is None:
        raise UnknownNameError("goal relation", f"{rel}{cats}", [f"{r}{c}" for r, c in table])
    return fn(world, robot, *args)
