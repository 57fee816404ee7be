"""nodtamp.cli_demos: the demo and domain commands' parsers and the demonstrator script loader."""

from __future__ import annotations

import argparse

import pytest

from nodtamp.cli import main
from nodtamp.cli_demos import _load_script, add_demo_commands
from nodtamp.errors import InvalidInputError


def test_the_demo_commands_are_registered_with_their_defaults():
    parser = argparse.ArgumentParser()
    add_demo_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["add-demo", "domains/tabletop", "x.npz"])
    assert (args.steps, args.train, args.no_train) == (2000, False, False)
    assert parser.parse_args(["record-demos"]).out == "domains/tabletop/demos"
    assert parser.parse_args(["record-demo", "a.scene.json", "s.py"]).name is None
    with pytest.raises(SystemExit):
        parser.parse_args(["add-demo", "d", "x.npz", "--train", "--no-train"])


def test_a_demo_script_must_define_demonstrate_and_skills(tmp_path):
    with pytest.raises(InvalidInputError, match="existing .py file"):
        _load_script(tmp_path / "missing.py")
    broken = tmp_path / "broken.py"
    broken.write_text("import not_a_module_anywhere\n")
    with pytest.raises(InvalidInputError, match="ModuleNotFoundError"):
        _load_script(broken)
    half = tmp_path / "half.py"
    half.write_text("def demonstrate(view):\n    yield from ()\n")
    with pytest.raises(InvalidInputError, match="no SKILLS"):
        _load_script(half)
    whole = tmp_path / "whole.py"
    whole.write_text("NAME = 'mine'\nSKILLS = ['pick']\ndef demonstrate(view):\n    yield from ()\n")
    assert _load_script(whole).NAME == "mine"


def test_record_demo_with_a_bad_script_is_an_error_not_a_traceback(tmp_path, capsys):
    assert main(["record-demo", str(tmp_path / "none.scene.json"), str(tmp_path / "none.py")]) == 2
    assert "demo script" in capsys.readouterr().err
