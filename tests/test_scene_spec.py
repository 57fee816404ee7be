"""Scene specs (<stem>.scene.json): explicit objects and task layouts, errors naming the file, line and key."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from nodtamp.errors import InvalidInputError, PDDLError
from nodtamp.planning.problem import load_problem
from nodtamp.planning.scene_spec import SceneSpec

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


def test_explicit_and_task_specs_load():
    three = SceneSpec.load(PROBLEMS / "three_mugs.scene.json")
    assert three.task is None and "cabinet" in three.names
    cab = three.object("cabinet")
    assert cab.instance == {"for_mug": "mug_2"} and cab.yaw == pytest.approx((math.radians(-20), math.radians(20)))
    tch = SceneSpec.load(PROBLEMS / "table_clear_hard.scene.json")
    assert tch.task == "TableClearHard" and tch.split == "test" and tch.objects == ()


def test_scene_spec_errors_name_the_file_and_key(tmp_path):
    d = json.loads((PROBLEMS / "three_mugs.scene.json").read_text())
    d["objects"][0]["instance"] = {"for_mug": "bin_0"}
    p = tmp_path / "s.scene.json"
    p.write_text(json.dumps(d, indent=1))
    with pytest.raises(PDDLError, match=r"s\.scene\.json:\d+: for_mug of 'cabinet' must name a mug.* at 'bin_0'"):
        SceneSpec.load(p)
    d = json.loads((PROBLEMS / "three_mugs.scene.json").read_text())
    d["objects"][1]["colour"] = "red"
    p.write_text(json.dumps(d, indent=1))
    with pytest.raises(PDDLError, match=r"unknown key of object 'bin_0'; valid keys: .* at 'colour'"):
        SceneSpec.load(p)
    p.write_text('{"task": "TableClearHard",\n "split": "tset"}')
    with pytest.raises(PDDLError, match=r"s\.scene\.json:2: split must be 'test' or 'demo' at 'tset'"):
        SceneSpec.load(p)
    p.write_text('{"task": "TableClearHard",,}')
    with pytest.raises(PDDLError, match=r"s\.scene\.json:1: invalid JSON"):
        SceneSpec.load(p)
    with pytest.raises(InvalidInputError, match="scene spec"):
        load_problem(PROBLEMS / "table_clear.pddl", scene_spec=tmp_path / "missing.scene.json")


def _write(tmp_path, d):
    p = tmp_path / "nan.scene.json"
    p.write_text(json.dumps(d, indent=1))  # json writes NaN / Infinity, and Python's reader takes them back
    return p


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda o: o.__setitem__("x", [0.3, float("nan")]), "x[1]"),
        (lambda o: o.__setitem__("yaw_deg", [float("-inf"), 0.0]), "yaw_deg[0]"),
        (lambda o: o.__setitem__("instance", {"params": {"height": float("nan")}}), "instance.params.height"),
    ],
)
def test_nan_or_infinity_in_an_object_is_rejected_at_load_naming_file_object_and_key(tmp_path, edit, key):
    d = json.loads((PROBLEMS / "three_mugs.scene.json").read_text())
    edit(d["objects"][3])  # mug_2
    p = _write(tmp_path, d)
    line = next(i for i, ln in enumerate(p.read_text().splitlines(), 1) if '"mug_2"' in ln)
    pattern = rf"^.*nan\.scene\.json:{line}: {re.escape(key)} of object 'mug_2' must "
    with pytest.raises(PDDLError, match=pattern + r"be a finite number \(not NaN or infinity\)") as e:
        SceneSpec.load(p)
    assert e.value.path == str(p) and e.value.token == key
    with pytest.raises(PDDLError, match="finite"):
        load_problem(PROBLEMS / "three_mugs.pddl", scene_spec=p)


def test_nan_settle_time_is_rejected_at_load(tmp_path):
    p = _write(tmp_path, {"task": "TableClearHard", "settle_s": float("nan")})
    with pytest.raises(PDDLError, match=r"nan\.scene\.json:\d+: settle_s must be a finite number .* at 'settle_s'"):
        SceneSpec.load(p)
