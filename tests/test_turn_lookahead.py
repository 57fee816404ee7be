"""A placement turned about its symmetry axis so that it and a later skill on the placed object are in
reach (real Panda kinematics; stand-like clouds drawn here; fake adapted skills)."""

from __future__ import annotations

import dataclasses
import functools
from types import SimpleNamespace

import numpy as np
import pytest

from nodtamp.geometry import make_pose
from nodtamp.perception import PointCloud
from nodtamp.planning.turn_lookahead import (
    Foreseen,
    choose_turn,
    circle_centre,
    insertion_axis,
    later_skill_on,
    symmetric_under_turn,
    tracked_from_pre_pose,
    turned,
    widest_run_middle,
)
from nodtamp.sim import HOME_JOINTS
from nodtamp.sim.kinematics import PandaKinematics
from nodtamp.skills import HAND_OBJECT, OBJECT_OBJECT

AXIS = np.array([0.5, 0.1])


@dataclasses.dataclass(frozen=True, eq=False)
class _Adapted:
    """The fields of an AdaptedSkill the look-ahead reads."""

    skill: object
    T_world_ee: np.ndarray
    T_world_query: np.ndarray | None = None
    T_ee_query: np.ndarray | None = None
    constraints: dict = dataclasses.field(default_factory=dict)
    bindings: dict = dataclasses.field(default_factory=dict)
    corrections_used: tuple = ()
    meta: dict = dataclasses.field(default_factory=dict)
TOP_Z = 0.15
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


def _stand(hole_radius=0.012, half_width=0.02, notch=False) -> np.ndarray:
    """A post's top face (1 mm grid) around a round hole at AXIS, and its four side walls; ``notch``: a
    block standing on the top face at one side of the hole, which a turn does not map onto itself."""
    g = np.arange(-half_width, half_width + 1e-9, 0.001)
    X, Y = np.meshgrid(g, g)
    top = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, TOP_Z)])
    top = top[np.hypot(top[:, 0], top[:, 1]) > hole_radius]
    z = np.arange(0.02, TOP_Z, 0.002)
    walls = [np.column_stack([np.full(z.size * g.size, s * half_width), np.tile(g, z.size), np.repeat(z, g.size)])
             for s in (-1, 1)]
    walls += [w[:, [1, 0, 2]] for w in walls]
    pts = np.vstack([top, *walls])
    if notch:
        h = np.arange(TOP_Z, TOP_Z + 0.01, 0.001)
        side = np.linspace(-0.004, 0.004, 9)
        block = np.column_stack([np.full(h.size * 9, hole_radius + 0.001), np.tile(side, h.size), np.repeat(h, 9)])
        pts = np.vstack([pts, block])
    return pts + np.array([AXIS[0], AXIS[1], 0.0])


def _frame(peg_radius=0.007) -> np.ndarray:
    """A peg standing in the hole as a camera saw it lying down (half its shell), and an arm on top."""
    a = np.linspace(0.0, np.pi, 25)
    z = np.arange(TOP_Z - 0.05, TOP_Z + 0.06, 0.002)
    shell = np.column_stack([np.tile(peg_radius * np.cos(a), z.size), np.tile(peg_radius * np.sin(a), z.size),
                             np.repeat(z, a.size)])
    arm = np.column_stack([np.linspace(0.0, 0.1, 50), np.zeros(50), np.full(50, TOP_Z + 0.06)])
    return np.vstack([shell, arm]) + np.array([AXIS[0], AXIS[1], 0.0])


def test_a_turn_keeps_its_axis_and_a_full_turn_is_none():
    T = make_pose(np.eye(3), [0.7, 0.3, 0.2])
    assert np.allclose(turned(T, AXIS, 2 * np.pi), T)
    on_axis = make_pose(np.eye(3), [AXIS[0], AXIS[1], 0.4])
    assert np.allclose(turned(on_axis, AXIS, 1.0)[:3, 3], on_axis[:3, 3])
    quarter = turned(T, AXIS, np.pi / 2)
    assert np.allclose(quarter[:2, 3] - AXIS, [-(0.3 - AXIS[1]), 0.7 - AXIS[0]])


def test_a_half_seen_peg_gives_its_axis_not_its_points_mean():
    peg = _frame()
    assert np.linalg.norm(circle_centre(peg[:-50, :2]) - AXIS) < 1e-6
    axis = insertion_axis(peg, _stand())
    assert axis is not None and np.linalg.norm(axis - AXIS) < 5e-4
    assert np.linalg.norm(peg[:-50, :2].mean(0) - AXIS) > 0.003  # the mean is off the axis


def test_nothing_inside_the_target_has_no_axis():
    above = _frame() + np.array([0.0, 0.0, 0.2])
    assert insertion_axis(above, _stand()) is None


def test_a_round_hole_maps_onto_itself_under_any_turn_and_a_notched_one_does_not():
    for deg in (15, 40, 90, 180):
        assert symmetric_under_turn(_stand(), AXIS, np.radians(deg))
    for deg in (15, 90):
        assert not symmetric_under_turn(_stand(notch=True), AXIS, np.radians(deg))


def _seen_stand(notch: bool, seed: int) -> np.ndarray:
    """A round hole's post as the cameras see it: its top face sampled sparsely (pixel footprints 2.5 mm
    apart, 0.5 mm noise), the hole's inside wall only on the side facing away from the cameras (a third of
    the way round, 2 cm deep); ``notch``: a block standing on the top face at the rim, seen from above too."""
    rng = np.random.default_rng(seed)
    hole, half = 0.012, 0.02
    g = np.arange(-half, half + 1e-9, 0.0025)
    top = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + rng.uniform(-0.001, 0.001, 2)
    top = top[np.hypot(top[:, 0], top[:, 1]) > hole]
    top = np.column_stack([top, np.full(len(top), TOP_Z)])
    a = rng.uniform(np.radians(120), np.radians(240), 60)
    wall = np.column_stack([hole * np.cos(a), hole * np.sin(a), TOP_Z - rng.uniform(0.002, 0.02, 60)])
    pts = [top, wall]
    if notch:
        pts.append(np.column_stack([rng.uniform(hole + 0.001, hole + 0.005, 30), rng.uniform(-0.004, 0.004, 30),
                                    TOP_Z + rng.uniform(0.0, 0.01, 30)]))
    return np.vstack(pts) + rng.normal(0.0, 0.0005, (sum(map(len, pts)), 3)) + [AXIS[0], AXIS[1], 0.0]


@pytest.mark.parametrize("seed", range(3))
def test_a_round_hole_seen_sparsely_and_from_one_side_still_maps_onto_itself(seed):
    """Only the rim's top, which every camera above sees, has to map onto itself, and a sparse sample may
    leave a few turned points between samples; the axis estimated 1.5 mm off. A block on the rim still
    breaks the symmetry."""
    off = AXIS + [0.0015, 0.0]
    for deg in (45, 90, 180):
        assert symmetric_under_turn(_seen_stand(False, seed), off, np.radians(deg))
        assert not symmetric_under_turn(_seen_stand(True, seed), off, np.radians(deg))


def _cand(mode, params, bindings, label):
    return SimpleNamespace(skill=SimpleNamespace(mode=mode, params=params, target=params[-1], label=label),
                           bindings=bindings, label=label)


PICK_FRAME = _cand(HAND_OBJECT, ("f",), {"f": "frame"}, "frame_pick")
INSERT = _cand(OBJECT_OBJECT, ("f", "s"), {"f": "frame", "s": "stand"}, "frame_stand_insert")
PICK_TOOL = _cand(HAND_OBJECT, ("t",), {"t": "tool"}, "tool_pick")
HANG = _cand(OBJECT_OBJECT, ("t", "f"), {"t": "tool", "f": "frame"}, "tool_hang")


def test_the_later_skill_is_the_one_that_puts_the_next_picked_object_onto_the_placed_one():
    plan = [PICK_FRAME, INSERT, PICK_TOOL, HANG]
    assert later_skill_on(plan, 1, "frame") == (PICK_TOOL, HANG)
    assert later_skill_on(plan, 1, "stand") is None
    assert later_skill_on(plan, 2, "frame") is None
    other = _cand(OBJECT_OBJECT, ("t", "s"), {"t": "tool", "s": "stand"}, "tool_on_stand")
    assert later_skill_on([PICK_FRAME, INSERT, PICK_TOOL, other], 1, "frame") is None


def _look(stand, hang_xy, hand_offset_m=0.0):
    """choose_turn on a placement at the hole whose later skill is a top-down pose at ``hang_xy`` (before
    any turn); the hand holds the placed object ``hand_offset_m`` along +x from the hole's axis (0: on the
    axis, in reach at any heading)."""
    kin = PandaKinematics()
    place = make_pose(TOP_DOWN, [AXIS[0] + hand_offset_m, AXIS[1], TOP_Z + 0.12])[None]
    hang = make_pose(TOP_DOWN, [hang_xy[0], hang_xy[1], 0.25])[None]
    clouds = {"frame": PointCloud("frame", "frame", _frame().astype(np.float32)),
              "stand": PointCloud("stand", "stand", stand.astype(np.float32))}

    def adapted(skill, poses):
        # Straight down onto the key pose, as the demo moved (demo_direction reads the query frames).
        down = np.stack([poses[-1] @ make_pose(np.eye(3), [0, 0, -0.05]), poses[-1]])
        return _Adapted(SimpleNamespace(T_world_query=down), poses, down, constraints={("tool", "gripper"): np.eye(4)})

    def adapt(skill, clouds, bindings, constraints, **_):
        return adapted(skill, hang if skill.mode != HAND_OBJECT else make_pose(TOP_DOWN, [0.4, -0.2, 0.1])[None])

    trackable = functools.partial(tracked_from_pre_pose, kin, HOME_JOINTS, 0, 0.08, 0.12, 0.10)
    turn = choose_turn(adapted(INSERT.skill, place), "frame", "stand", clouds, place[-1], (PICK_TOOL, HANG), adapt,
                       trackable)
    return turn, hang, trackable, place


def test_a_later_skill_in_reach_leaves_the_placement_as_it_is():
    turn, _, _, _ = _look(_stand(), (0.6, 0.1))
    assert turn is not None and not turn.fired and turn.theta_rad == 0.0


def test_the_turn_taken_is_the_middle_of_the_widest_run_read_around_the_circle():
    assert widest_run_middle([False] * 5) is None
    assert widest_run_middle([True] * 4) == 0
    assert widest_run_middle([False, True, True, True, False, True, False, False]) == 2
    # The run 6, 7, 0, 1 wraps around; of its middles 7 and 0, index 0 is nearer no turn.
    assert widest_run_middle([True, True, False, True, False, False, True, True]) == 0
    # Two runs as long: the one whose middle is nearer index 0 around the circle.
    assert widest_run_middle([False, False, False, True, False, True, False, False]) == 3


@pytest.mark.parametrize("notch", [False, True])
def test_a_later_skill_out_of_reach_turns_a_round_hole_placement_into_the_turns_that_reach(notch):
    far = (1.05, 0.1)  # 1.05 m ahead of the robot's base: beyond the Panda's reach
    turn, hang, trackable, _ = _look(_stand(notch=notch), far)
    assert turn is not None and turn.fired
    if notch:
        assert turn.theta_rad == 0.0  # not symmetric: left as it is
        return
    assert turn.theta_rad != 0.0
    down = np.array([0.0, 0.0, 0.05])
    reach = [trackable(turned(hang, turn.axis_xy, np.radians(15.0 * k)), down, False) for k in range(24)]
    k = int(round(np.degrees(turn.theta_rad) / 15.0)) % 24
    assert reach[k] and not reach[0]
    assert k == widest_run_middle(reach)


def test_a_placement_out_of_reach_at_its_heading_is_turned_where_it_and_the_later_skill_reach():
    """The later skill is on the axis (in reach at every turn), but the hand holds the placed object 40 cm
    out along +x: at the planned heading it would have to reach 0.9 m ahead of the base. The placement is
    turned to the middle of the turns from which its own pre-poses can be tracked."""
    turn, _, trackable, place = _look(_stand(), tuple(AXIS), hand_offset_m=0.4)
    down = np.array([0.0, 0.0, 0.05])
    assert not trackable(place, down, False)
    assert turn is not None and turn.fired and turn.theta_rad != 0.0
    reach = [trackable(turned(place, turn.axis_xy, np.radians(15.0 * k)), down, False) for k in range(24)]
    k = int(round(np.degrees(turn.theta_rad) / 15.0)) % 24
    assert reach[k] and not reach[0]
    assert k == widest_run_middle(reach)


def test_the_plan_takes_the_later_skill_as_the_turned_look_ahead_foresaw_it():
    """The turned hang whose reach the look-ahead checked is the one given for that skill in the grasp it was
    adapted in (or that grasp turned half a turn, the hang's TCP turned with it); another grasp, another
    minimum, or after keep(None), the skill is adapted afresh."""
    turn, hang, _, _ = _look(_stand(), (1.05, 0.1))
    assert turn.theta_rad != 0.0
    np.testing.assert_allclose(turn.later.T_world_ee, turned(hang, turn.axis_xy, turn.theta_rad))
    calls = []

    def adapt(skill, clouds, bindings, state, rank=0, **_):
        calls.append(rank)
        return _Adapted(skill, hang)

    foreseen = Foreseen(adapt)
    skill = turn.later.skill  # the demo skill the look-ahead adapted (a plan's candidates hold one each)
    foreseen.keep(turn)
    state = {("tool", "gripper"): np.eye(4) + 1e-12}
    got = foreseen(skill, {}, {}, state)
    assert calls == [] and got.meta["foreseen"] == 1.0
    np.testing.assert_array_equal(got.T_world_ee, turn.later.T_world_ee)
    half_turn = np.diag([-1.0, -1.0, 1.0, 1.0])
    variant = foreseen(skill, {}, {}, {("tool", "gripper"): half_turn})  # the pick's other grasp variant
    np.testing.assert_allclose(variant.T_world_ee, turn.later.T_world_ee @ half_turn)
    other_grasp = {("tool", "gripper"): make_pose(np.eye(3), [0.0, 0.0, 0.01])}
    assert foreseen(skill, {}, {}, other_grasp).T_world_ee is hang
    assert foreseen(skill, {}, {}, state, rank=1).T_world_ee is hang
    foreseen.keep(None)
    assert foreseen(skill, {}, {}, state).T_world_ee is hang and calls == [0, 1, 0]
