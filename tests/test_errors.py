"""Errors name the bad input and the valid choices; the CLI rejects bad input clearly."""

from __future__ import annotations

import pytest

from nodtamp.cli import build_parser, main
from nodtamp.errors import DemoFormatError, InvalidInputError, NodTampError, PDDLError, UnknownNameError


def test_every_error_is_a_nodtamp_error_and_says_what_is_valid():
    e = UnknownNameError("category", "cup", ["mug", "bowl"])
    assert isinstance(e, NodTampError) and isinstance(e, KeyError)
    assert str(e) == "unknown category 'cup'; valid choices: 'bowl', 'mug'"
    e = InvalidInputError("cloud", "shape (5, 2)", "shape (N, 3)")
    assert "cloud" in str(e) and "(N, 3)" in str(e) and isinstance(e, ValueError)
    assert str(PDDLError("p.pddl", 12, "(onn", "unknown predicate")) == "p.pddl:12: unknown predicate at '(onn'"
    assert "no gripper switch" in str(DemoFormatError("d.npz", "no gripper switch"))


def test_cli_rejects_unknown_category_with_choices(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train-ndf", "--category", "teapot"])
    err = capsys.readouterr().err
    assert "teapot" in err and "mug" in err and "cabinet" in err


def test_cli_reports_nodtamp_errors_without_traceback(capsys, tmp_path):
    assert main(["train-ndf", "--category", "mug", "--steps", "0", "--run-dir", str(tmp_path), "--no-export"]) == 2
    assert "nodtamp: error: invalid TrainConfig.steps: got 0; expected an integer >= 1" in capsys.readouterr().err
