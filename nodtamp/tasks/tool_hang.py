"""ToolHang (after robomimic): insert the frame's peg into the stand, then hang the tool on the hook."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from nodtamp.geometry import invert_pose, make_pose
from nodtamp.shapes import HangFrame, ShapeInstance, Stand, Tool, demo_toolhang, toolhang_set
from nodtamp.sim.kinematics import FINGERTIP_BEYOND_TCP_M
from nodtamp.tasks.scene import Scene
from nodtamp.tasks.task import PlacementRange, Task, offset_along_approach, reachable

__all__ = [
    "FRAME_INSERT_DEPTH_M",
    "ToolHang",
    "frame_grasp_tcp",
    "frame_resting_pose",
    "frame_stand_pose",
    "hang_waypoints",
    "tool_grasp_tcp",
    "tool_hook_pose",
]

# The peg stops this far into the hole (the hole is 6 cm deep; the tip stays 1 cm above its floor).
FRAME_INSERT_DEPTH_M = 0.05
# Fingertips this far above the table in a top-down grasp of a part lying on it.
FINGERTIP_CLEARANCE_M = 0.0012


def _lift_for(tcp_height: float) -> float:
    """How far to raise a top-down TCP at ``tcp_height`` above the table so the fingertips clear it."""
    return max(0.0, FINGERTIP_BEYOND_TCP_M + FINGERTIP_CLEARANCE_M - tcp_height)


def frame_resting_pose(frame: HangFrame) -> np.ndarray:
    """``T_table_frame`` of the frame lying on the table: peg along world -x (its bottom end away from the
    robot), hook arm along world +y, the frame's y-axis pointing down; peg axis ``peg_radius`` above z = 0."""
    R = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return make_pose(R, [0.0, 0.0, frame.peg_radius])


def frame_grasp_tcp(frame: HangFrame) -> np.ndarray:
    """``T_frame_tcp`` of the frame grasp, raised along its approach so a top-down grasp of the lying
    frame keeps the fingertips off the table."""
    T = frame.frame("grasp").copy()
    T[:3, 3] -= _lift_for(frame.peg_radius) * T[:3, 2]
    return T


def frame_stand_pose(
    frame: HangFrame, stand: Stand, T_world_stand: np.ndarray, depth: float = FRAME_INSERT_DEPTH_M
) -> np.ndarray:
    """Ground-truth ``T_world_frame`` with the peg ``depth`` metres into the stand's hole (arm along the
    stand's +x)."""
    T_hole_down = make_pose(None, [0.0, 0.0, depth])
    return T_world_stand @ stand.frame("hole") @ T_hole_down @ invert_pose(frame.frame("peg_tip"))


def tool_grasp_tcp(tool: Tool) -> np.ndarray:
    """``T_tool_tcp`` of the top-down handle grasp, raised so the fingertips keep off the table."""
    T = tool.frame("grasp").copy()
    T[:3, 3] -= _lift_for(tool.ring_bar_radius) * T[:3, 2]
    return T


def tool_hook_pose(
    tool: Tool,
    frame: HangFrame,
    T_world_frame: np.ndarray,
    along_m: float = 0.0,
    raise_m: float = 0.0,
    tilt: float = 0.0,
) -> np.ndarray:
    """``T_world_tool`` with the ring's centre on the hook arm's axis at the hook point, moved ``along_m``
    along the arm (towards its tip) and ``raise_m`` towards the tip's side (the frame's z-axis made
    perpendicular to the arm: "up" for a frame standing in its stand). With ``tilt`` 0 the ring's axis
    runs along the arm and the handle points straight down; ``tilt`` (radians) leans the ring's top
    towards the peg (its axis turns from the arm direction towards "up"), the handle swinging towards the
    arm's end."""
    T_hook = T_world_frame @ frame.frame("hook")
    a = T_hook[:3, 0]
    z = T_hook[:3, 2]
    up = z - a * (a @ z)
    up /= np.linalg.norm(up)
    c, s = math.cos(tilt), math.sin(tilt)
    n = c * a + s * up  # ring axis (tool z)
    u = -s * a + c * up  # the ring's own "up" within its plane; the handle points along -u
    R = np.column_stack([-u, np.cross(n, -u), n])
    T_world_ring = make_pose(R, T_hook[:3, 3] + along_m * a + raise_m * up)
    return T_world_ring @ invert_pose(tool.frame("ring"))


HANG_TILT = math.radians(45.0)


def hang_waypoints(
    tool: Tool, frame: HangFrame, tilt: float = HANG_TILT
) -> list[tuple[str, float, float, float]]:
    """Ring waypoints ``(label, along_m, raise_m, tilt)`` (see :func:`tool_hook_pose`) that thread the ring
    over the hook's tip with the most clearance.

    A ring held square to the arm must clear the tip's top and the arm's underside at once, which leaves
    r_in - (h + r_a) ~ 0-5 mm. Tilted by 45 deg, its top and bottom are 2 R sin(tilt) apart along the
    arm (R = tube centre-line radius), so the top can pass over the tip (``over``: high) while the bottom
    is still beyond the arm's end (``past_tip``); the ring is then lowered (``lowered``) so its bottom
    goes under the arm, slid to the hook point (``at_hook``), turned square (``square``) and let down onto
    the arm (``resting``). Along-arm positions are relative to the hook point (70 % of the arm).
    """
    from nodtamp.shapes.hang_frame import HOOK_POINT_FRAC, TIP_RADIUS_FRAC

    r_in, r_b, r_a = tool.ring_inner_radius, tool.ring_bar_radius, frame.arm_radius
    R = r_in + r_b
    x_end = (1.0 - HOOK_POINT_FRAC) * frame.arm_length
    x_tip_near = x_end - r_a - TIP_RADIUS_FRAC * r_a
    s, c = math.sin(tilt), math.cos(tilt)
    # The ring's parts within r_a + r_b of its centre plane y = 0 (those that can touch arm or tip)
    # lie at angles phi >= asin((r_a + r_b) / R) from the sides.
    near = math.sqrt(max(0.0, 1.0 - ((r_a + r_b) / R) ** 2))
    top_passed = x_tip_near + R * s - r_b * c  # centre position where the top tube has passed the tip
    bottom_beyond = x_end + r_b * c - R * s * near  # ... and where the bottom still clears the arm's end
    x_thread = 0.5 * (top_passed + bottom_beyond)
    h_over = frame.tip_height + r_b - R * c * near + 0.006
    return [
        ("approach", x_thread + 0.04, h_over, tilt),
        ("over", x_thread, h_over, tilt),
        ("lowered", x_thread, 0.0, tilt),
        ("at_hook", 0.0, 0.0, tilt),
        ("square", 0.0, 0.0, 0.0),
        ("resting", 0.0, -(r_in - r_a) + 0.002, 0.0),
    ]


class ToolHang(Task):
    """Insert the frame into the stand (5 mm radial clearance), then hang the tool's ring on the frame's hook.

    Reset ranges: stand x in [0.55, 0.65], y in [-0.02, 0.06] m, yaw in [-110, -70] deg (the hook arm
    points to the robot's right, -y, where a hand pointing along it stays comfortable); frame lying flat
    with its peg bottom at x in [0.52, 0.62], y in [0.15, 0.24] m, yaw +-18 deg; tool flat, ring centre x
    in [0.42, 0.52], y in [-0.28, -0.20] m, yaw in [150, 210] deg (handle towards the robot).
    """

    name = "ToolHang"
    description = "insert the frame into the stand, then hang the tool on the frame's hook"
    roles = {"stand": "stand", "frame": "frame", "tool": "tool"}
    dependents = {"stand": ("frame", "tool"), "frame": ("stand", "tool"), "tool": ("stand", "frame")}
    placement_order = ("stand", "frame", "tool")
    reset_ranges = {
        "stand": PlacementRange(
            (0.55, 0.65), (-0.02, 0.06), (-math.pi / 2 - math.pi / 9, -math.pi / 2 + math.pi / 9)
        ),
        "frame": PlacementRange((0.52, 0.62), (0.15, 0.24), (-math.pi / 10, math.pi / 10)),
        "tool": PlacementRange((0.42, 0.52), (-0.28, -0.20), (math.pi - math.pi / 6, math.pi + math.pi / 6)),
    }

    def demo_instances(self) -> dict[str, ShapeInstance]:
        stand, frame, tool = demo_toolhang()
        return {"stand": stand, "frame": frame, "tool": tool}

    def test_instances(self) -> list[dict[str, ShapeInstance]]:
        sets = [toolhang_set(i, "test") for i in range(9)]
        return [{"stand": s, "frame": f, "tool": t} for s, f, t in sets]

    def goal(self) -> tuple[tuple[str, ...], ...]:
        return (("in", "frame", "stand"), ("on", "tool", "frame"))

    def resting_pose(self, name: str, instance: ShapeInstance) -> np.ndarray:
        if name == "frame":
            assert isinstance(instance, HangFrame)
            return frame_resting_pose(instance)
        return np.eye(4)

    def _feasible(self, placements: Mapping[str, np.ndarray], instances: Mapping[str, ShapeInstance]) -> bool:
        stand, frame, tool = instances["stand"], instances["frame"], instances["tool"]
        assert isinstance(stand, Stand) and isinstance(frame, HangFrame) and isinstance(tool, Tool)
        G_f = placements["frame"] @ frame_grasp_tcp(frame)
        T_in = frame_stand_pose(frame, stand, placements["stand"])
        G_in = T_in @ frame_grasp_tcp(frame)
        above = G_in.copy()
        above[2, 3] += 0.05
        G_t = placements["tool"] @ tool_grasp_tcp(tool)
        hang = [
            tool_hook_pose(tool, frame, T_in, al, rz, tl) @ tool_grasp_tcp(tool)
            for _, al, rz, tl in hang_waypoints(tool, frame)
        ]
        return reachable(
            [G_f, offset_along_approach(G_f, 0.1), G_in, above, G_t, offset_along_approach(G_t, 0.1), *hang]
        )

    def assembled_scene(self, scene: Scene) -> Scene:
        """The scene after the first stage: the frame inserted in the stand (ground-truth pose), the tool
        still on the table; goal: the tool on the frame."""
        stand = scene.object("stand")
        frame = scene.object("frame")
        assert isinstance(stand.instance, Stand) and isinstance(frame.instance, HangFrame)
        T = frame_stand_pose(frame.instance, stand.instance, stand.T_world_obj)
        objs = tuple(dataclasses.replace(o, T_world_obj=T) if o.name == "frame" else o for o in scene.objects)
        return dataclasses.replace(
            scene,
            objects=objs,
            goal=(("on", "tool", "frame"),),
            settle_s=1.5,
            meta={**scene.meta, "stage": "assembled"},
        )
