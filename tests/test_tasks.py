"""Tasks: registry, seeded layouts in their reset ranges, scene round trips and the success predicates."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import make_pose, rot_z
from nodtamp.shapes import Cabinet, get_family
from nodtamp.tasks import TASKS, Scene, get_task
from nodtamp.tasks.mug_insertion import mug_cabinet_pose
from nodtamp.tasks.tool_hang import frame_stand_pose, tool_hook_pose


def test_registry_and_unknown_task():
    assert set(TASKS) == {"MugPicking", "MugInsertion", "TableClear", "TableClearHard", "ToolHang"}
    assert get_task("ToolHang").name == "ToolHang"
    with pytest.raises(
        UnknownNameError, match=r"unknown task 'MugStacking'; valid choices: .*'MugInsertion'"
    ):
        get_task("MugStacking")


def test_held_out_test_instances():
    task = get_task("MugPicking")
    mugs = [s["mug"] for s in task.test_instances()]
    assert len(mugs) == 9
    assert all(m != get_family("mug").demo_instance() for m in mugs)
    sets = get_task("MugInsertion").test_instances()
    assert all(
        isinstance(s["cabinet"], Cabinet) and s["cabinet"].interior_height <= s["mug"].height + 0.015 + 1e-9
        for s in sets
    )


@pytest.mark.parametrize("name", ["MugInsertion", "ToolHang"])
def test_make_scene_is_seeded_and_in_range(name):
    task = get_task(name)
    a, b, c = task.make_scene(3), task.make_scene(3), task.make_scene(4)
    for oa, ob in zip(a.objects, b.objects, strict=True):
        np.testing.assert_array_equal(oa.T_world_obj, ob.T_world_obj)
    assert any(
        not np.allclose(oa.T_world_obj, oc.T_world_obj) for oa, oc in zip(a.objects, c.objects, strict=True)
    )
    for o in a.objects:
        rng = task.reset_ranges[o.name]
        x, y = o.T_world_obj[:2, 3]
        if name == "ToolHang" and o.name == "frame":
            continue  # its origin is offset from the placed point by the lying pose
        assert rng.x[0] <= x <= rng.x[1] and rng.y[0] <= y <= rng.y[1]
    assert a.objects[0].instance == task.test_instances()[3][a.objects[0].name]


def test_make_scene_overrides_and_errors():
    task = get_task("MugInsertion")
    mug = get_family("mug").test_instances()[5]
    sc = task.make_scene(0, mug=mug)
    assert sc.object("mug").instance == mug
    assert sc.object("cabinet").instance == Cabinet.for_mug(mug)  # rebuilt to fit the given mug
    with pytest.raises(UnknownNameError, match="'bowl'"):
        task.make_scene(0, bowl=mug)
    with pytest.raises(InvalidInputError, match="cabinet"):
        task.make_scene(0, mug=mug, cabinet=get_family("bin").demo_instance())
    with pytest.raises(UnknownNameError, match="split"):
        task.make_scene(0, split="train")


def test_scene_json_round_trip():
    sc = get_task("TableClearHard").make_scene(2)
    back = Scene.from_dict(json.loads(json.dumps(sc.to_dict())))
    assert back.goal == sc.goal and back.names == sc.names
    for a, b in zip(sc.objects, back.objects, strict=True):
        assert a.instance == b.instance
        np.testing.assert_allclose(a.T_world_obj, b.T_world_obj, atol=1e-9)


@pytest.fixture(scope="module")
def insertion():
    task = get_task("MugInsertion")
    scene = task.make_scene(0, split="demo")
    b = task.make_backend(scene)
    yield task, scene, b
    b.close()


def test_mug_on_table_is_not_inserted(insertion):
    task, scene, b = insertion
    ok, details = task.check_success(b.world, b.robot, scene)
    assert not ok and not details["in mug cabinet"]["holds"]


def test_mug_in_cabinet_accepted_and_fallen_mug_rejected(insertion):
    task, scene, b = insertion
    w = b.world
    mug, cab = scene.object("mug").instance, scene.object("cabinet").instance
    T_goal = mug_cabinet_pose(mug, cab, w.get_pose("cabinet"))
    T_goal[2, 3] += 0.003
    with w.saved_state():
        w.set_pose("mug", T_goal)
        w.settle()
        ok, details = task.check_success(w, b.robot, scene)
        assert ok, details
    with w.saved_state():
        # Lying on its side inside the cabinet (it "fell over").
        lying = T_goal @ make_pose(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), [0.0, 0.0, mug.top_radius])
        w.set_pose("mug", lying)
        w.settle()
        ok, details = task.check_success(w, b.robot, scene)
        assert not ok and details["in mug cabinet"]["tilt_deg"] > 45


def test_bin_and_pick_predicates():
    task = get_task("TableClear")
    scene = task.make_scene(1)
    with task.make_backend(scene) as b:
        w = b.world
        ok, details = task.check_success(w, b.robot, scene)
        assert not ok and not details["in mug_0 bin_0"]["holds"]  # mugs start on the table
        T_bin = w.get_pose("bin_0")
        w.set_pose("mug_0", T_bin @ make_pose(None, [0.0, 0.0, 0.03]))
        w.settle()
        _, details = task.check_success(w, b.robot, scene)
        assert details["in mug_0 bin_0"]["holds"] and not details["in mug_1 bin_1"]["holds"]
    pick = get_task("MugPicking")
    sc = pick.make_scene(0)
    with pick.make_backend(sc) as b:
        w = b.world
        w.set_pose(
            "mug",
            w.get_pose("mug")
            @ make_pose(rot_z(0.0) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), [0.0, 0.0, 0.05]),
        )
        w.settle()
        assert not pick.check_success(w, b.robot, sc)[0]  # fallen over on the table, not held


def test_toolhang_predicates():
    task = get_task("ToolHang")
    scene = task.make_scene(0, split="demo")
    with task.make_backend(scene) as b:
        w = b.world
        stand, frame, tool = (scene.object(n).instance for n in ("stand", "frame", "tool"))
        ok, details = task.check_success(w, b.robot, scene)
        assert not ok and not details["in frame stand"]["holds"] and not details["on tool frame"]["holds"]
        w.set_pose("frame", frame_stand_pose(frame, stand, w.get_pose("stand")))
        w.settle(max_s=2.0)
        _, details = task.check_success(w, b.robot, scene)
        assert details["in frame stand"]["holds"], details
        # Ring resting on the hook arm: hung.
        low = -(tool.ring_inner_radius - frame.arm_radius) + 0.001
        w.set_pose("tool", tool_hook_pose(tool, frame, w.get_pose("frame"), 0.0, low))
        w.settle(max_s=2.0)
        ok, details = task.check_success(w, b.robot, scene)
        assert ok, details
        # A tool on the floor is not hung.
        w.set_pose("tool", make_pose(None, [1.2, 0.0, -0.69]))
        w.settle()
        ok, details = task.check_success(w, b.robot, scene)
        assert not ok and details["on tool frame"]["on_table_or_floor"]
        assert math.isinf(details["on tool frame"]["arm_axis_radial_in_ring_m"])


def test_cabinet_admits_a_handle_grasp_but_not_a_rim_grasp():
    """TableClearHard's premise: at the stowed pose a hand on the handle clears the cabinet, a hand on the
    rim (top-down) hits it."""
    task = get_task("MugInsertion")
    scene = task.make_scene(0, split="demo")
    with task.make_backend(scene) as b:
        mug, cab = scene.object("mug").instance, scene.object("cabinet").instance
        cabinet_id = b.world.object("cabinet").body_id
        T_goal = mug_cabinet_pose(mug, cab, b.world.get_pose("cabinet"))
        kin = b.robot.kinematics
        q_handle = kin.solve(T_goal @ mug.frame("handle_grasp"))
        assert q_handle is not None
        assert b.robot.collisions(q_handle, obstacles=[cabinet_id]) == []
        q_rim = kin.solve(T_goal @ mug.frame("rim_grasp"))
        assert q_rim is None or b.robot.collisions(q_rim, obstacles=[cabinet_id])


def test_hand_clear_of_box_rejects_an_approach_into_the_cabinet():
    from nodtamp.tasks.mug_insertion import handle_approach_clear
    from nodtamp.tasks.task import hand_clear_of_box

    box = ((-0.1, -0.1, 0.0), (0.1, 0.1, 0.1))
    # A TCP approaching along +y towards the box: clear 25 cm away, not 9 cm away (the fingertips reach it).
    T = make_pose(np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]), [0.0, -0.35, 0.05])
    assert hand_clear_of_box([T], np.eye(4), box)
    assert not hand_clear_of_box([make_pose(T[:3, :3], [0.0, -0.09, 0.05])], np.eye(4), box)
    # The same check moved rigidly with the box frame.
    T_wb = make_pose(rot_z(0.7), [0.5, 0.2, 0.0])
    assert hand_clear_of_box([T_wb @ T], T_wb, box)
    assert not hand_clear_of_box([T_wb @ make_pose(T[:3, :3], [0.0, -0.09, 0.05])], T_wb, box)

    # A mug whose handle points at the cabinet next to it leaves no room for the handle grasp's approach.
    mug = get_family("mug").demo_instance()
    cab = Cabinet.for_mug(mug)
    T_cab = make_pose(np.eye(3), [0.65, 0.25, 0.0])
    handle_towards = make_pose(rot_z(math.pi / 2), [0.55, 0.06, 0.0])
    handle_away = make_pose(rot_z(-math.pi / 2), [0.55, -0.1, 0.0])
    assert not handle_approach_clear(mug, handle_towards, cab, T_cab)
    assert handle_approach_clear(mug, handle_away, cab, T_cab)


def test_cabinet_is_deeper_than_wide():
    # A square footprint made the NDF's principal frame turn with the camera view (DEPTH_RATIO's comment).
    from nodtamp.shapes.cabinet import DEPTH_RATIO

    for c in get_family("cabinet").test_instances():
        assert c.interior_depth == pytest.approx(DEPTH_RATIO * c.interior_width)
        sx, sy, _ = c.outer_size
        assert sx > 1.3 * sy


# (x, y, yaw) of every object, drawn by the layout code before rejections were tallied (recorded from the
# commit before nodtamp.tasks.layout existed): tallying must not change a single draw of any seed.
LAYOUTS_BEFORE_TALLIES = {
    ("TableClearHard", 0): {"cabinet": [0.697336, 0.219546, 0.100891], "bin": [0.66745, -0.277902, -0.210111],
                            "mug_0": [0.43219, -0.140126, 1.606643], "mug_1": [0.35486, 0.066007, 0.820915]},
    ("TableClearHard", 1): {"cabinet": [0.71225, 0.235366, 0.128431], "bin": [0.641772, -0.25456, 0.288122],
                            "mug_0": [0.45363, -0.111346, 1.747478], "mug_1": [0.355379, 0.113076, 1.689426]},
    ("ToolHang", 0): {"stand": [0.613696, 0.001583, -1.891257], "frame": [0.521653, 0.223194, 1.830138],
                      "tool": [0.480664, -0.22164, -3.095909]},
    ("three_mugs", 0): {"cabinet": [0.705692, 0.192798, -0.226607], "bin_0": [0.353984, 0.461769, -0.059378],
                        "bin_1": [0.655494, -0.28007, 0.007224], "mug_2": [0.441921, -0.146931, 1.972311],
                        "mug_0": [0.405247, 0.115684, 1.134827], "mug_1": [0.38462, -0.339028, 1.905366]},
}
# The tallies of those draws (layouts drawn, and rejected per check).
REJECTIONS = {
    ("TableClearHard", 0): {"tries": 53, "footprint": 48, "reach": 0, "approach": 4, "other": 0},
    ("TableClearHard", 1): {"tries": 153, "footprint": 146, "reach": 0, "approach": 6, "other": 0},
    ("ToolHang", 0): {"tries": 1, "footprint": 0, "reach": 0, "approach": 0, "other": 0},
    ("three_mugs", 0): {"tries": 26, "footprint": 22, "reach": 0, "approach": 3, "other": 0},
}


@pytest.mark.parametrize("key", sorted(LAYOUTS_BEFORE_TALLIES))
def test_layouts_are_the_ones_drawn_before_rejections_were_tallied(key):
    from pathlib import Path

    import nodtamp
    from nodtamp.tasks import make_scene

    name, seed = key
    if name in TASKS:
        scene = get_task(name).make_scene(seed)
    else:
        scene = make_scene(nodtamp.load_problem(Path(__file__).parents[1] / "problems" / f"{name}.pddl"), seed)
    got = {
        o.name: [float(o.T_world_obj[0, 3]), float(o.T_world_obj[1, 3]),
                 math.atan2(o.T_world_obj[1, 0], o.T_world_obj[0, 0])]
        for o in scene.objects
    }
    assert set(got) == set(LAYOUTS_BEFORE_TALLIES[key])
    for obj, xyyaw in LAYOUTS_BEFORE_TALLIES[key].items():
        np.testing.assert_allclose(got[obj], xyyaw, atol=2e-6, err_msg=obj)
    rej = scene.meta["layout_rejections"]
    assert rej == REJECTIONS[key]
    # Every drawn layout but the accepted one was rejected by exactly one check.
    assert sum(rej[k] for k in ("footprint", "reach", "approach", "other")) == rej["tries"] - 1
    json.dumps(scene.to_dict())  # the tallies travel with the scene


def _spec_file(tmp_path, objects, reach=None):
    spec = {"format_version": 1, "objects": objects}
    if reach is not None:
        spec["reach"] = reach
    p = tmp_path / "s.scene.json"
    p.write_text(json.dumps(spec))
    return p


def test_a_spec_with_no_layout_names_the_objects_and_the_check(tmp_path, monkeypatch):
    from nodtamp.errors import LayoutError, NodTampError
    from nodtamp.tasks import task as task_module
    from nodtamp.tasks.spec import scene_from_spec_file

    # Two mugs drawn at the same spot: every layout overlaps, and the second mug is the one not placed.
    same = {"x": [0.40, 0.40], "y": [0.0, 0.0]}
    crowded = _spec_file(tmp_path, [{"name": "a", "category": "mug", **same}, {"name": "b", "category": "mug", **same}])
    with pytest.raises(LayoutError) as e:
        scene_from_spec_file(crowded, 0)
    err = e.value
    assert isinstance(err, NodTampError) and isinstance(err, RuntimeError)
    assert err.tries == task_module.MAX_LAYOUT_TRIES and err.rejections["footprint"] == err.tries
    assert err.objects == [("b", {"footprint (overlaps a)": err.tries})]
    assert "b (footprint (overlaps a) 1000)" in str(err) and "seed 0" in str(err)
    # A mug beyond the Panda's reach with its pick checked: IK rejects every layout (fewer tries: IK is slow).
    monkeypatch.setattr(task_module, "MAX_LAYOUT_TRIES", 4)
    far = _spec_file(tmp_path, [{"name": "far", "category": "mug", "x": [1.3, 1.4], "y": [0.0, 0.1]}],
                     reach=[["holding", "far"]])
    with pytest.raises(LayoutError, match=r"far \(mug_grasps_reachable 4\)") as e:
        scene_from_spec_file(far, 0)
    assert e.value.rejections == {"footprint": 0, "reach": 4, "approach": 0, "other": 0}


def test_a_task_check_outside_the_primitives_counts_as_other():
    from nodtamp.tasks.mug_picking import MugPicking

    class NearMugPicking(MugPicking):  # a task whose own extra check rejects mugs beyond x = 0.45 m
        def _feasible(self, placements, instances):
            return placements["mug"][0, 3] < 0.45 and super()._feasible(placements, instances)

    scene = NearMugPicking().make_scene(0)
    rej = scene.meta["layout_rejections"]
    assert scene.object("mug").T_world_obj[0, 3] < 0.45
    assert rej["other"] == rej["tries"] - 1 - rej["reach"] and rej["footprint"] == rej["approach"] == 0


def test_reach_layouts_waive_the_demo_approach_check_only():
    from nodtamp.errors import UnknownNameError
    from nodtamp.tasks.layout import LayoutFilter, filtering

    task = get_task("TableClearHard")
    full = task.make_scene(0)
    with filtering("reach") as which:
        assert which is LayoutFilter.REACH
        reach = task.make_scene(0)
    rej = reach.meta["layout_rejections"]
    # Without the approach check, the layouts it rejected are kept: the same draws, accepted sooner.
    assert rej["approach"] == 0 and rej["tries"] <= full.meta["layout_rejections"]["tries"]
    assert full.meta["layout_rejections"]["approach"] > 0
    assert (reach.meta["layout_filter"], full.meta["layout_filter"]) == ("reach", "all")
    assert task.make_scene(0).meta["layout_rejections"] == full.meta["layout_rejections"]  # the filter is undone
    with pytest.raises(UnknownNameError, match="layout filter.*reach"):
        filtering("approach-only")
