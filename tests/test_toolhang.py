"""Tests of the ToolHang sets: consistent parts, the peg fits the hole, the ring hangs on the hook, grasps,
and exact collision decompositions that keep the hole and the ring open."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nodtamp.shapes import FAMILIES, ShapeInstance, toolhang_set
from nodtamp.shapes.mesh_io import load_convex_hulls


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def surface_points(instance: ShapeInstance, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    mesh = instance.mesh()
    points, face_index = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return points, mesh.face_normals[face_index]


def jaw_points(T: np.ndarray, half_gap: float) -> np.ndarray:
    """Points where the two fingertips sit, +-half_gap along the closing (y) axis of a grasp frame."""
    return np.array([T[:3, 3] + half_gap * T[:3, 1], T[:3, 3] - half_gap * T[:3, 1]])


def test_toolhang_sets_are_consistent() -> None:
    sets = [toolhang_set(i) for i in range(24)] + [toolhang_set(i, "test") for i in range(9)]
    sets.append(toolhang_set(np.random.default_rng(5)))
    for stand, frame, tool in sets:
        assert stand.hole_radius == pytest.approx(frame.peg_radius + 0.005)
        assert tool.ring_inner_radius >= frame.arm_radius + 0.008
    assert toolhang_set(0) == (FAMILIES["stand"].demo_instance(), FAMILIES["frame"].demo_instance(),
                               FAMILIES["tool"].demo_instance())  # fmt: skip
    for i, part in enumerate(("stand", "frame", "tool")):
        assert FAMILIES[part].test_instances()[4] == toolhang_set(4, "test")[i]


def test_stand_hole_is_open_and_the_peg_fits() -> None:
    for stand, frame, _ in [toolhang_set(0), toolhang_set(3, "test")]:
        T_hole = stand.frame("hole")
        assert np.allclose(T_hole[:3, 2], [0, 0, -1])
        below = T_hole[:3, 3] + np.outer(np.linspace(0.001, stand.hole_depth - 0.001, 30), T_hole[:3, 2])
        assert not stand.occupancy(below).any()
        assert stand.occupancy((T_hole[:3, 3] + (stand.hole_depth + 0.002) * T_hole[:3, 2])[None])[0]
        # peg tip frame aligned with the hole frame, then pushed 5.5 cm down the hole: no collision
        T_insert = np.eye(4)
        T_insert[2, 3] = stand.hole_depth - 0.005
        T_stand_frame = T_hole @ T_insert @ np.linalg.inv(frame.frame("peg_tip"))
        points, _ = surface_points(frame, 3000)
        assert not stand.occupancy(transform(T_stand_frame, points)).any()
        assert np.allclose(T_stand_frame[:3, 0], [1, 0, 0])  # the hook arm points along stand +x


def test_tool_ring_hangs_on_the_hook() -> None:
    _, frame, tool = toolhang_set(0)
    R_y90 = np.array([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1.0]])  # tool ring axis -> arm axis
    T_frame_tool = frame.frame("hook") @ R_y90 @ np.linalg.inv(tool.frame("ring"))
    points, _ = surface_points(tool, 3000)
    assert not frame.occupancy(transform(T_frame_tool, points)).any()
    assert frame.occupancy(frame.frame("hook")[:3, 3][None])[0]


def test_toolhang_grasps() -> None:
    _, frame, tool = toolhang_set(0)
    T = frame.frame("grasp")
    assert frame.occupancy(T[:3, 3][None])[0]
    assert abs(T[2, 2]) < 1e-12 and abs(T[2, 1]) < 1e-12  # horizontal approach, horizontal closing
    assert not frame.occupancy(jaw_points(T, frame.peg_radius + 0.002)).any()
    T = tool.frame("grasp")
    assert tool.occupancy(T[:3, 3][None])[0] and np.allclose(T[:3, 2], [0, 0, -1])
    assert not tool.occupancy(jaw_points(T, tool.handle_width / 2 + 0.002)).any()
    T_tip = frame.frame("peg_tip")
    assert np.allclose(T_tip[:3, 3], 0) and np.allclose(T_tip[:3, 2], [0, 0, -1])


# --------------------------------------------------------------------------------------------------------
# exact collision decompositions


def test_exact_collision_keeps_the_tool_ring_open(tmp_path) -> None:
    tool = FAMILIES["tool"].demo_instance()
    hulls = load_convex_hulls(tool.collision_obj(tmp_path))
    centre = tool.frame("ring")[:3, 3]
    r_free = tool.ring_inner_radius - 0.001  # just inside the ring's hole
    probes = centre + r_free * np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 24)])
    probes = np.vstack([centre, probes])
    assert not any(h.contains(probes).any() for h in hulls)
    # and the hulls still cover the tool's surface
    points, normals = surface_points(tool, 500)
    covered = np.zeros(len(points), dtype=bool)
    for hull in hulls:
        covered |= hull.contains(points - 0.001 * normals)
    assert covered.mean() > 0.95


def test_exact_collision_keeps_the_stand_hole_open(tmp_path) -> None:
    stand = FAMILIES["stand"].demo_instance()
    hulls = load_convex_hulls(stand.collision_obj(tmp_path))
    T = stand.frame("hole")
    axis = T[:3, 3] + np.outer(np.linspace(0.001, stand.hole_depth - 0.001, 20), T[:3, 2])
    assert not any(hull.contains(axis).any() for hull in hulls)
    solid = np.random.default_rng(0).uniform(stand.bounds[0], stand.bounds[1], (2000, 3))
    solid = solid[stand.occupancy(solid)]
    covered = np.zeros(len(solid), dtype=bool)
    for hull in hulls:
        covered |= hull.contains(solid)
    assert covered.mean() > 0.99
