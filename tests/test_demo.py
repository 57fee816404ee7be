"""The demo file format: loading the shipped demos, lossless save/load, format errors, steps, its layer."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

import nodtamp.skills.demo as demo_module
from nodtamp.backend import EESetpoints, GripperCommand
from nodtamp.errors import DemoFormatError
from nodtamp.skills.demo import DEMO_FORMAT_VERSION, GRIPPER_FORCE_N, demo_to_steps, load_demo, save_demo

SHIPPED = Path(__file__).resolve().parents[1] / "domains" / "tabletop" / "demos"
NAMES = ("frame_stand", "mug_handle_cabinet", "mug_rim_bin", "tool_hang")


@pytest.mark.parametrize("name", NAMES)
def test_shipped_demos_load(name):
    path = SHIPPED / f"{name}.npz"
    if not path.exists():
        pytest.skip(f"{path} not recorded yet (nodtamp record-demos)")
    demo = load_demo(path)
    assert demo.name == name and len(demo.skills) == 2
    assert set(demo.clouds) == set(demo.steps.object_names)
    assert demo.steps.gripper_closed.any()
    assert demo.gripper_force_n == GRIPPER_FORCE_N
    # The scene stays the file's plain record (ground truth, read by the tasks layer only).
    assert isinstance(demo.scene, dict) and {o["name"] for o in demo.scene["objects"]} == set(demo.clouds)


def test_save_load_round_trip_is_lossless(tmp_path):
    src = SHIPPED / "mug_handle_cabinet.npz"
    demo = load_demo(src)
    npz, js = save_demo(demo, tmp_path)
    assert (npz.name, js.name) == ("mug_handle_cabinet.npz", "mug_handle_cabinet.json")
    assert json.loads(js.read_text()) == json.loads(src.with_suffix(".json").read_text())
    with np.load(src) as a, np.load(npz) as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
            assert a[k].dtype == b[k].dtype, k
    back = load_demo(js)
    assert back.skills == demo.skills and back.meta == demo.meta and back.scene == demo.scene
    assert back.clouds["mug"].category == "mug"


def _copy(src: Path, out: Path, *, arrays=None, drop_arrays=(), meta=None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    with np.load(src.with_suffix(".npz")) as z:
        data = {k: z[k] for k in z.files if k not in drop_arrays}
    data.update(arrays or {})
    np.savez(out / src.with_suffix(".npz").name, **data)
    m = json.loads(src.with_suffix(".json").read_text())
    m.update(meta or {})
    (out / src.with_suffix(".json").name).write_text(json.dumps(m))
    return out / src.with_suffix(".npz").name


def test_bad_files_fail_clearly(tmp_path):
    with pytest.raises(DemoFormatError, match="not found"):
        load_demo(tmp_path / "missing.npz")
    src = SHIPPED / "mug_rim_bin.npz"
    with np.load(src) as z:
        T = len(z["time_s"])
    cases = {
        "version": (dict(meta={"format_version": DEMO_FORMAT_VERSION + 1}), "format_version 2, expected 1"),
        "array": (dict(drop_arrays=("T_world_obj",)), "missing arrays ['T_world_obj']"),
        "shape": (dict(arrays={"gripper_closed": np.zeros(T - 1, bool)}), "inconsistent shapes"),
    }
    for case, (kw, needle) in cases.items():
        path = _copy(src, tmp_path / case, **kw)
        with pytest.raises(DemoFormatError, match=needle.replace("[", r"\[").replace("]", r"\]")) as e:
            load_demo(path)
        assert str(tmp_path / case) in str(e.value), case


def test_demo_to_steps_splits_at_gripper_switches():
    demo = load_demo(SHIPPED / "mug_rim_bin.npz")
    steps = demo_to_steps(demo)
    assert [type(x) for x in steps] == [EESetpoints, GripperCommand, EESetpoints, GripperCommand, EESetpoints]
    assert sum(len(x) for x in steps if isinstance(x, EESetpoints)) == len(demo.steps) - 1
    close, release = demo.skills[0]["end"], demo.skills[1]["end"]
    assert steps[1].close and not steps[3].close and steps[1].wait_s == 0.0
    assert len(steps[0]) == close - 1 and len(steps[2]) == release - close
    np.testing.assert_array_equal(steps[0].T_world_ee, demo.steps.T_world_ee[1:close])
    commanded = demo_to_steps(demo, use_commanded=True)
    np.testing.assert_array_equal(commanded[0].T_world_ee, demo.steps.T_world_ee_command[1:close])


def test_the_format_does_not_know_tasks_shapes_or_the_simulator():
    tree = ast.parse(Path(demo_module.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }  # function-local imports included
    bad = [m for m in imported if m.startswith(("nodtamp.tasks", "nodtamp.shapes", "nodtamp.sim", "pybullet"))]
    assert bad == []
