"""Ground-truth success predicates, evaluated in the simulator after the robot let go and the scene settled.

Each predicate returns ``(holds, details)`` where ``details`` is a JSON-able dict of the measured
quantities (for reports). They read object poses and shapes from the world: ground truth lives in
``nodtamp.tasks`` only and planning must never call these.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nodtamp.geometry import invert_pose, transform_points
from nodtamp.shapes import Bin, Bowl, Cabinet, HangFrame, Mug, Stand, Tool

__all__ = [
    "bowl_stacked",
    "frame_in_stand",
    "held",
    "mug_in_bin",
    "mug_in_cabinet",
    "mug_lifted",
    "released_and_at_rest",
    "tilt_deg",
    "tool_on_hook",
]

Result = tuple[bool, dict[str, Any]]


def tilt_deg(T_world_obj: np.ndarray) -> float:
    """Angle between the object's z-axis and the world z-axis (degrees)."""
    return float(math.degrees(math.acos(float(np.clip(T_world_obj[2, 2], -1.0, 1.0)))))


def released_and_at_rest(
    world: Any, robot: Any, name: str, lin_tol: float = 0.02, ang_tol: float = 0.2
) -> Result:
    """The robot does not touch the object and it is (nearly) still."""
    obj = world.object(name)
    touching = robot.touching(obj.body_id)
    rest = world.at_rest(name, lin_tol, ang_tol)
    return (not touching and rest), {"robot_contact": bool(touching), "at_rest": bool(rest)}


def held(world: Any, robot: Any, name: str) -> bool:
    """Both fingers touch the object."""
    left, right = robot.finger_contacts(world.object(name).body_id)
    return bool(left and right)


def _body_points(mug: Mug, n: int = 48) -> np.ndarray:
    """Points on the cup's outer rim and base circles (object frame), the body without the handle."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rings = []
    for z in (0.0, mug.height):
        r = float(mug.outer_radius(z))
        rings.append(np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)], 1))
    return np.concatenate(rings)


def mug_in_cabinet(
    world: Any, robot: Any, mug_name: str, cabinet_name: str, tol: float = 0.004, max_tilt_deg: float = 15.0
) -> Result:
    """The mug's cup (body without the handle) lies inside the cabinet's interior box (``tol`` metres of
    slack for hull contact), upright relative to the cabinet, released and at rest."""
    mug = world.object(mug_name).instance
    cab = world.object(cabinet_name).instance
    assert isinstance(mug, Mug) and isinstance(cab, Cabinet)
    T_cab_mug = invert_pose(world.get_pose(cabinet_name)) @ world.get_pose(mug_name)
    pts = transform_points(T_cab_mug, _body_points(mug))
    (lo, hi) = cab._cavity()
    lo = np.array(lo) - tol
    hi = np.array(hi) + tol
    lo[0] = (
        -float(cab.outer_size[0]) / 2 - tol
    )  # the cavity box overshoots the open face; use the face itself
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    tilt = float(math.degrees(math.acos(float(np.clip(T_cab_mug[2, 2], -1, 1)))))
    rest_ok, rest = released_and_at_rest(world, robot, mug_name)
    ok = bool(inside.all()) and tilt <= max_tilt_deg and rest_ok
    return ok, {"body_inside_fraction": float(inside.mean()), "tilt_deg": tilt, **rest}


def mug_in_bin(world: Any, robot: Any, mug_name: str, bin_name: str, tol: float = 0.005) -> Result:
    """The mug's centre of mass lies inside the bin's interior box (up to the rim + 2 cm), the mug is
    below the rim top + its height (it fell in, not balanced on the wall), released and at rest."""
    mug_obj = world.object(mug_name)
    b = world.object(bin_name).instance
    assert isinstance(b, Bin)
    T_bin_mug = invert_pose(world.get_pose(bin_name)) @ world.get_pose(mug_name)
    com = transform_points(T_bin_mug, mug_obj.T_obj_com[None, :3, 3])[0]
    (lo, hi) = b._cavity()
    lo = np.array(lo) - tol
    hi = np.array([hi[0] + tol, hi[1] + tol, b.size_z + 0.02])
    inside = bool(np.all((com >= lo) & (com <= hi)))
    rest_ok, rest = released_and_at_rest(world, robot, mug_name)
    return inside and rest_ok, {"com_in_bin_frame": com.round(4).tolist(), "com_inside": inside, **rest}


def mug_lifted(world: Any, robot: Any, mug_name: str, min_lift_m: float = 0.05) -> Result:
    """The mug is held by both fingers, its lowest point at least ``min_lift_m`` above the table."""
    mug = world.object(mug_name).instance
    verts = transform_points(world.get_pose(mug_name), np.asarray(mug.mesh().vertices))
    lowest = float(verts[:, 2].min())
    is_held = held(world, robot, mug_name)
    return (lowest >= min_lift_m and is_held), {"lowest_point_z": lowest, "held": is_held}


def frame_in_stand(
    world: Any,
    robot: Any,
    frame_name: str,
    stand_name: str,
    min_depth_m: float = 0.02,
    max_tilt_deg: float = 15.0,
) -> Result:
    """The frame's peg is in the stand's hole: peg tip within the hole radius of its axis and at least
    ``min_depth_m`` below the post top, the peg within ``max_tilt_deg`` of the hole axis; released
    and at rest."""
    stand = world.object(stand_name).instance
    assert isinstance(stand, Stand) and isinstance(world.object(frame_name).instance, HangFrame)
    T_stand_frame = invert_pose(world.get_pose(stand_name)) @ world.get_pose(frame_name)
    tip = T_stand_frame[:3, 3]
    rho = float(np.hypot(tip[0], tip[1]))
    depth = float(stand.top_z - tip[2])
    tilt = float(math.degrees(math.acos(float(np.clip(T_stand_frame[2, 2], -1, 1)))))
    rest_ok, rest = released_and_at_rest(world, robot, frame_name)
    ok = rho <= stand.hole_radius + 0.001 and depth >= min_depth_m and tilt <= max_tilt_deg and rest_ok
    return ok, {"tip_radial_m": rho, "insertion_depth_m": depth, "tilt_deg": tilt, **rest}


def tool_on_hook(world: Any, robot: Any, tool_name: str, frame_name: str) -> Result:
    """The tool's ring encircles the frame's hook arm (the arm's axis crosses the ring's plane inside the
    ring hole), the tool touches neither table nor floor, released and at most swinging gently."""
    tool = world.object(tool_name).instance
    frame = world.object(frame_name).instance
    assert isinstance(tool, Tool) and isinstance(frame, HangFrame)
    T_ring_frame = invert_pose(world.get_pose(tool_name) @ tool.frame("ring")) @ world.get_pose(frame_name)
    # The arm's axis from the peg (x = 0) to the arm's end, in the ring frame (ring plane z = 0).
    a = transform_points(
        T_ring_frame, np.array([[frame.peg_radius, 0.0, frame.arm_z], [frame.arm_length, 0.0, frame.arm_z]])
    )
    dz = a[1, 2] - a[0, 2]
    encircled = False
    radial = float("inf")
    if abs(dz) > 1e-9:
        s = -a[0, 2] / dz
        if 0.0 <= s <= 1.0:
            hit = a[0] + s * (a[1] - a[0])
            radial = float(np.hypot(hit[0], hit[1]))
            encircled = radial < tool.ring_inner_radius
    on_table = world.in_contact(tool_name, "table") or world.in_contact(tool_name, "floor")
    # A hung tool may still swing gently about the arm (a pendulum with little damping): "at rest" here
    # means slow (< 5 cm/s, < 1 rad/s), not still.
    rest_ok, rest = released_and_at_rest(world, robot, tool_name, lin_tol=0.05, ang_tol=1.0)
    ok = encircled and not on_table and rest_ok
    return ok, {
        "arm_axis_radial_in_ring_m": radial,
        "encircled": encircled,
        "on_table_or_floor": on_table,
        **rest,
    }


def bowl_stacked(
    world: Any, robot: Any, upper_name: str, lower_name: str, max_radial_frac: float = 0.35,
    max_tilt_deg: float = 15.0,
) -> Result:
    """The upper bowl rests in (or on the rim of) the lower one: its base centre within
    ``max_radial_frac`` of the lower bowl's rim radius from the lower bowl's axis and between the lower
    bowl's floor (3 mm of slack) and its rim, tilted at most ``max_tilt_deg`` from the lower bowl's axis,
    touching neither table nor floor, released and at rest."""
    upper, lower = world.object(upper_name).instance, world.object(lower_name).instance
    assert isinstance(upper, Bowl) and isinstance(lower, Bowl)
    T_lower_upper = invert_pose(world.get_pose(lower_name)) @ world.get_pose(upper_name)
    base = T_lower_upper[:3, 3]
    radial = float(np.hypot(base[0], base[1]))
    tilt = float(math.degrees(math.acos(float(np.clip(T_lower_upper[2, 2], -1, 1)))))
    within = radial <= max_radial_frac * lower.rim_radius and lower.wall - 0.003 <= base[2] <= lower.height
    on_table = world.in_contact(upper_name, "table") or world.in_contact(upper_name, "floor")
    rest_ok, rest = released_and_at_rest(world, robot, upper_name)
    ok = within and tilt <= max_tilt_deg and not on_table and rest_ok
    return ok, {
        "base_radial_m": radial,
        "base_height_m": float(base[2]),
        "tilt_deg": tilt,
        "on_table_or_floor": on_table,
        **rest,
    }
