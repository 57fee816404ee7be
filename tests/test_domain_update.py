"""``add_demo`` / ``nodtamp add-demo``: a demo becomes operators or fails with the reason, and a failure
leaves the domain folder as it was."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from nodtamp.errors import DemoFormatError, UnknownNameError
from nodtamp.ndf import load_model
from nodtamp.planning.domain_update import MissingWeightsError, add_demo

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_DIR = ROOT / "domains" / "tabletop"
NEW_DEMO = "bowl_stack"  # the worked example's demo (examples/bowl_stack)


def _copy_domain(dst: Path, without: tuple[str, ...] = (NEW_DEMO,), emit: bool = False) -> Path:
    """domains/tabletop without the given demos; ``emit``: with its domain files emitted without them
    (as the domain was before the demos were added)."""
    shutil.copytree(DOMAIN_DIR, dst, ignore=shutil.ignore_patterns(*(f"{n}.*" for n in without)))
    if emit:
        from nodtamp.planning.emit import build_domain, write_domain

        write_domain(build_domain(dst))
    return dst


def _snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and ".cache" not in p.parts
    }


def _relabelled(tmp: Path, second: dict, name: str = "mug_rim_stack") -> Path:
    """The shipped mug_rim_bin demo under another name with its second label changed."""
    out = tmp / "new_demo"
    out.mkdir(exist_ok=True)
    shutil.copy(DOMAIN_DIR / "demos" / "mug_rim_bin.npz", out / f"{name}.npz")
    meta = json.loads((DOMAIN_DIR / "demos" / "mug_rim_bin.json").read_text())
    meta["name"] = name
    meta["skills"][1].update(second)
    (out / f"{name}.json").write_text(json.dumps(meta))
    return out / f"{name}.npz"


def test_an_unknown_skill_type_names_the_line_to_add_and_changes_nothing(tmp_path):
    dom = _copy_domain(tmp_path / "dom")
    before = _snapshot(dom)
    demo = _relabelled(tmp_path, {"name": "mug_bin_drop"})
    pattern = r"mug_rim_stack\.npz: skill 'mug_bin_drop' is of type 'drop'.*\"drop\": \"on\""
    with pytest.raises(DemoFormatError, match=pattern):
        add_demo(dom, demo)
    assert _snapshot(dom) == before
    assert not list(tmp_path.glob(".add-demo-*"))  # the staging folder is gone


def test_a_label_naming_an_object_not_in_the_scene(tmp_path):
    dom = _copy_domain(tmp_path / "dom")
    before = _snapshot(dom)
    demo = _relabelled(tmp_path, {"objects": ["mug", "ghost_bin"]})
    with pytest.raises(DemoFormatError, match=r"'ghost_bin', which is not in the demo's scene \(objects: mug, bin\)"):
        add_demo(dom, demo)
    assert _snapshot(dom) == before


def test_a_category_without_weights_names_the_train_command(tmp_path):
    dom = _copy_domain(tmp_path / "dom")
    before = _snapshot(dom)
    demo = _relabelled(tmp_path, {"name": "mug_bin_place"})

    def no_bin(category):
        if category == "bin":
            raise UnknownNameError("NDF category", category, ["mug"])
        return load_model(category)

    with pytest.raises(MissingWeightsError, match=r"'bin'.*`nodtamp train-ndf --category bin`.*not changed"):
        add_demo(dom, demo, model_provider=no_bin)
    assert _snapshot(dom) == before
    # A training callback that leaves the category untrained is not taken for one that trained it.
    calls = []
    with pytest.raises(MissingWeightsError):
        add_demo(dom, demo, model_provider=no_bin, train=calls.append)
    assert calls == ["bin"] and _snapshot(dom) == before


def test_cli_add_demo_declines_training_without_a_terminal(tmp_path, capsys):
    from nodtamp.cli import main

    dom = _copy_domain(tmp_path / "dom")
    before = _snapshot(dom)
    demo = _relabelled(tmp_path, {"name": "mug_bin_drop"})
    assert main(["add-demo", str(dom), str(demo), "--no-train"]) == 2
    assert '"drop": "on"' in capsys.readouterr().err
    assert main(["add-demo", str(dom), str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    assert _snapshot(dom) == before


def test_re_adding_a_shipped_demo_under_a_new_name_extends_its_operator(tmp_path):
    """A second demo of an existing skill type: no new operator, the old one gains its labels."""
    dom = _copy_domain(tmp_path / "dom")
    demo = _relabelled(tmp_path, {"name": "mug_again_bin_place"}, name="mug_rim_bin_2")
    meta = json.loads(demo.with_suffix(".json").read_text())
    meta["skills"][0]["name"] = "mug_rim_pick_again"
    demo.with_suffix(".json").write_text(json.dumps(meta))
    update = add_demo(dom, demo)
    assert update.added_operators == () and set(update.changed_operators) == {"pick-mug", "place-mug-bin"}
    assert (dom / "demos" / "mug_rim_bin_2.npz").exists()
    ops = {o.name: o for o in update.domain.operators}
    assert ops["place-mug-bin"].labels == ("mug_bin_place", "mug_again_bin_place")
    assert "mug_again_bin_place" in (dom / "domain.json").read_text()


STACK_PROBLEM = """(define (problem stack_two_bowls)
  (:domain tabletop)
  (:objects bowl_0 bowl_1 - bowl)
  (:init (handempty))
  (:goal (and (stacked bowl_0 bowl_1))))
"""
STACK_SEED = 0  # a development seed; any layout of the spec's ranges should do


def test_a_new_skill_end_to_end_record_add_solve_execute(tmp_path):
    """The issue's path for a user: from a domain without the bowl demo, record it through the public
    API, add it, then solve and execute a problem that needs the new skill, judged in the simulator."""
    import importlib.util

    import nodtamp
    from nodtamp.plan import Status
    from nodtamp.skills.demo import save_demo
    from nodtamp.tasks import make_backend
    from nodtamp.tasks.demo_session import record_demo_script
    from nodtamp.tasks.spec import scene_from_spec_file

    dom = _copy_domain(tmp_path / "tabletop", emit=True)
    assert "stack-bowl-bowl" not in (dom / "domain.pddl").read_text()
    example = ROOT / "examples" / "bowl_stack"
    spec = importlib.util.spec_from_file_location("bowl_stack_example", example / "demonstrate.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    scene = scene_from_spec_file(example / "demo.scene.json", seed=0)
    demo = record_demo_script(scene, script.demonstrate, script.NAME, script.SKILLS, goal=script.GOAL)
    save_demo(demo, tmp_path / "recorded")

    update = add_demo(dom, tmp_path / "recorded" / "bowl_stack.npz")
    assert set(update.added_operators) == {"pick-bowl", "stack-bowl-bowl"}
    assert "(stacked ?o - item ?t - item)" in (dom / "domain.pddl").read_text()

    (tmp_path / "stack.pddl").write_text(STACK_PROBLEM)
    scene_spec = {
        "format_version": 1,
        "objects": [
            {"name": "bowl_1", "category": "bowl", "instance": {"test_offset": 0},
             "x": [0.56, 0.64], "y": [0.14, 0.26], "yaw_deg": [0, 360]},
            {"name": "bowl_0", "category": "bowl", "instance": {"test_offset": 4},
             "x": [0.38, 0.46], "y": [0.12, 0.24], "yaw_deg": [0, 360]},
        ],
        "domain": str(dom),
    }
    (tmp_path / "stack.scene.json").write_text(json.dumps(scene_spec))
    problem = nodtamp.load_problem(tmp_path / "stack.pddl")
    sol = nodtamp.solve(problem, seed=STACK_SEED, backend=make_backend(problem, STACK_SEED))
    try:
        assert sol.status is Status.SOLVED, sol.messages
        assert sol.chosen_demos == ["bowl_rim_pick", "bowl_stack"]
        out = sol.execute()
        assert out.success, out.messages
    finally:
        sol.close()
