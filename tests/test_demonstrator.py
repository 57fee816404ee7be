"""The scripted demonstrator: recording the tabletop demos, saving them, open-loop replay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nodtamp.backend import EESetpoints, GripperCommand
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.skills.demo import demo_to_steps, load_demo, save_demo
from nodtamp.tasks.demonstrator import DEMOS, record_demo, replay_demo
from nodtamp.tasks.scene import Scene

SHIPPED = Path(__file__).resolve().parents[1] / "domains" / "tabletop" / "demos"


@pytest.fixture(scope="module")
def rim_demo(tmp_path_factory):
    demo = record_demo("mug_rim_bin", seed=0)
    out = tmp_path_factory.mktemp("demos")
    save_demo(demo, out)
    return demo, out


def test_recorded_demo_contents(rim_demo):
    demo, _ = rim_demo
    s = demo.steps
    T = len(s)
    assert s.T_world_ee.shape == (T, 4, 4) and s.gripper_closed.shape == (T,)
    assert s.finger_contacts.shape == (T, 2, 2) and s.T_world_obj.shape == (T, 2, 4, 4)
    assert np.allclose(np.diff(s.time_s), 1.0 / demo.control_hz)
    assert [k["name"] for k in demo.skills] == ["mug_rim_pick", "mug_bin_place"]
    close, release = demo.skills[0]["end"], demo.skills[1]["end"]
    assert not s.gripper_closed[close - 1] and s.gripper_closed[close] and not s.gripper_closed[release]
    mug = s.object_names.index("mug")
    # Both fingers touch the mug while it is carried; the simulator attached it only then.
    carried = slice(close + 20, release - 5)
    assert s.finger_contacts[carried, mug].all()
    attached = np.flatnonzero(s.held_object == mug)
    assert len(attached) and s.finger_contacts[attached, mug].all()
    assert demo.clouds["mug"].points.shape == (2000, 3)
    assert demo.meta["recording_goal"]["in mug bin"]["holds"]


def test_save_load_round_trip_and_replay(rim_demo):
    demo, out = rim_demo
    meta = json.loads((out / "mug_rim_bin.json").read_text())
    assert meta["format_version"] == 1 and meta["object_names"] == ["mug", "bin"]
    back = load_demo(out / "mug_rim_bin.npz")
    np.testing.assert_array_equal(back.steps.T_world_ee, demo.steps.T_world_ee)
    np.testing.assert_array_equal(back.clouds["mug"].points, demo.clouds["mug"].points)
    assert Scene.from_dict(back.scene).goal == (("in", "mug", "bin"),)
    steps = demo_to_steps(back)
    assert [type(x) for x in steps] == [EESetpoints, GripperCommand, EESetpoints, GripperCommand, EESetpoints]
    assert sum(len(x) for x in steps if isinstance(x, EESetpoints)) == len(demo.steps) - 1
    out1 = replay_demo(back, seed=1)
    assert out1.success, (out1.messages, out1.info.get("goal"))


def test_bad_inputs():
    with pytest.raises(UnknownNameError, match="'mug_handle_cabinet'"):
        record_demo("mug_juggle")
    with pytest.raises(InvalidInputError, match="layout noise"):
        replay_demo(load_demo(SHIPPED / "mug_rim_bin.npz"), layout_noise_m=-1.0)


def test_every_demo_has_a_shipped_file():
    """The scripted demos are shipped; the others were recorded from user code (the worked example)."""
    import json

    by_user = {p.stem for p in SHIPPED.glob("*.json")
               if json.loads(p.read_text()).get("recorded_by") == "nodtamp.tasks.demo_session"}
    assert by_user == {"bowl_stack"}
    assert sorted(DEMOS) == sorted(p.stem for p in SHIPPED.glob("*.npz") if p.stem not in by_user)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DEMOS))
def test_shipped_demos_replay(name):
    path = SHIPPED / f"{name}.npz"
    if not path.exists():
        pytest.skip(f"{path} not recorded yet")
    demo = load_demo(path)
    for seed in (0, 1, 2):
        out = replay_demo(demo, seed)
        assert out.success, (seed, out.messages, out.info.get("goal"))
