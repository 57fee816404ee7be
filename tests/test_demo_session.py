"""Recording a demonstration from user code: commands, labels, the goal check, errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.geometry import make_pose
from nodtamp.shapes import get_family
from nodtamp.skills import segment_demo
from nodtamp.skills.demo import load_demo, save_demo
from nodtamp.tasks.demo_session import DemoSession, Grip, MoveBy, MoveTo, record_demo_script
from nodtamp.tasks.scene import ObjectPlacement, Scene
from nodtamp.tasks.spec import scene_from_spec_file

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bowl_stack"


def _example_script():
    spec = importlib.util.spec_from_file_location("bowl_stack_example", EXAMPLE / "demonstrate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _one_bowl_scene() -> Scene:
    bowl = get_family("bowl").demo_instance()
    return Scene("one_bowl", 0, (ObjectPlacement("bowl", bowl, make_pose(t=(0.45, 0.0, 0.0))),))


def test_the_worked_example_records_a_pick_and_a_stack(tmp_path):
    script = _example_script()
    scene = scene_from_spec_file(EXAMPLE / "demo.scene.json", seed=0)
    demo = record_demo_script(scene, script.demonstrate, script.NAME, script.SKILLS, goal=script.GOAL)
    assert [d["name"] for d in demo.skills] == ["bowl_rim_pick", "bowl_stack"]
    assert [d["objects"] for d in demo.skills] == [["bowl_top"], ["bowl_top", "bowl_base"]]
    assert demo.meta["recording_goal"]["stacked bowl_top bowl_base"]["holds"]
    save_demo(demo, tmp_path)
    segs = segment_demo(load_demo(tmp_path / "bowl_stack.npz"))
    assert [(s.name, s.mode, s.objects) for s in segs] == [
        ("pick", "hand-object", ("bowl_top",)),
        ("stack", "object-object", ("bowl_top", "bowl_base")),
    ]
    assert set(load_demo(tmp_path / "bowl_stack.npz").clouds) == {"bowl_top", "bowl_base"}


def test_teleoperation_deltas_from_an_iterator():
    with DemoSession(_one_bowl_scene()) as session:
        z0 = session.view.T_world_ee()[2, 3]
        session.run(MoveBy((0.0, 0.0, -0.005), duration_s=0.1) for _ in range(10))
        assert session.view.T_world_ee()[2, 3] == pytest.approx(z0 - 0.05, abs=0.004)
        assert session.commands == 10


def test_bad_commands_and_labels_are_named():
    with DemoSession(_one_bowl_scene()) as session:
        far = make_pose(t=(2.0, 0.0, 0.5))
        with pytest.raises(InvalidInputError, match=r"command 0 \(MoveTo\).*reach"):
            session.run(MoveTo(far))
        with pytest.raises(InvalidInputError, match=r"T_world_ee.*\(3, 3\)"):
            session.run(MoveTo(np.eye(3)))
        with pytest.raises(InvalidInputError, match="MoveTo, MoveBy or Grip"):
            session.run(["close the gripper"])
        session.run([Grip(close=True, wait_s=0.3), Grip(close=False, wait_s=0.3)])
        # A close on nothing is one switch labelled, but two labels were given.
        with pytest.raises(InvalidInputError, match="2 labels, one per gripper switch"):
            session.finish("nothing", ["a_pick"])
    with DemoSession(_one_bowl_scene()) as session:
        with pytest.raises(UnknownNameError, match="ghost"):
            session.finish("x", [], goal=[("stacked", "bowl", "ghost")])
    with DemoSession.from_spec(EXAMPLE / "demo.scene.json") as session:
        session.run(MoveBy((0.0, 0.0, 0.02)))
        with pytest.raises(NodTampError, match=r"did not reach its goal \[\('stacked', 'bowl_top', 'bowl_base'\)\]"):
            session.finish("x", [], goal=[("stacked", "bowl_top", "bowl_base")])


def test_a_scene_spec_with_a_task_layout_is_refused(tmp_path):
    spec = tmp_path / "t.scene.json"
    spec.write_text('{"task": "MugPicking"}')
    with pytest.raises(InvalidInputError, match="explicit 'objects' list"):
        scene_from_spec_file(spec, seed=0)
