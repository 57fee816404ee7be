"""The command line: method choices from the registry, bench/demo dispatch to nodtamp.bench, report --readme."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from nodtamp import cli
from nodtamp.methods import METHODS


def _subparser(name: str):
    parser = cli.build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[name]


@pytest.mark.parametrize("command", ["solve", "eval"])
def test_method_choices_and_help_come_from_the_registry(command):
    sub = _subparser(command)
    assert all(name in sub.format_help() for name in METHODS)
    args = ["problems/tool_hang.pddl"] if command == "solve" else ["--task", "ToolHang"]
    for name in (*METHODS, "ours-paper+next_minimum"):
        assert sub.parse_args([*args, "--method", name]).method == name
    for bad in ("bogus", "ours-paper+bogus", "ours+next_minimum"):
        with pytest.raises(SystemExit):
            sub.parse_args([*args, "--method", bad])


def test_bench_and_demo_run_the_bench_package(monkeypatch, tmp_path):
    import nodtamp.bench.planning
    import nodtamp.bench.showcase

    seen = {}
    monkeypatch.setattr(nodtamp.bench.planning, "run_planning_benchmark",
                        lambda problem, **kw: seen.update(problem=problem, **kw))
    monkeypatch.setattr(nodtamp.bench.showcase, "run_demo", lambda out: seen.update(out=out))
    assert cli.main(["bench", "planning", "--quick", "--threads", "1"]) == 0
    assert seen["problem"] == "TableClearHard" and seen["seeds"] == 1 and seen["threads"] == 1
    assert cli.main(["demo", "--out", str(tmp_path)]) == 0
    assert seen["out"] == Path(tmp_path)


def test_report_readme_is_passed_to_build_report(monkeypatch, tmp_path):
    import nodtamp.report

    seen = {}

    def build_report(results_dir, out="docs/RESULTS.md", json_path=None, command="", readme=None):
        seen.update(results=results_dir, out=out, readme=readme)
        return {"success": {}}

    monkeypatch.setattr(nodtamp.report, "build_report", build_report)
    readme = tmp_path / "README.md"
    assert cli.main(["report", str(tmp_path), "--out", str(tmp_path / "R.md"), "--readme", str(readme)]) == 0
    assert seen == {"results": str(tmp_path), "out": str(tmp_path / "R.md"), "readme": str(readme)}
    assert cli.main(["report", str(tmp_path), "--out", str(tmp_path / "R.md")]) == 0
    assert seen["readme"] is None


def test_the_real_build_report_takes_readme():
    import nodtamp.report

    assert "readme" in inspect.signature(nodtamp.report.build_report).parameters


def test_train_ndf_without_cuda_names_the_device(tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    rc = cli.main(["train-ndf", "--category", "mug", "--steps", "1", "--device", "cuda", "--design", "local",
                   "--run-dir", str(tmp_path / "run"), "--no-export"])
    assert rc == 2
    assert "no CUDA" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_train_ndf_refuses_fewer_instances_than_the_fixed_split(tmp_path, capsys):
    rc = cli.main(["train-ndf", "--category", "mug", "--steps", "1", "--instances", "5",
                   "--run-dir", str(tmp_path / "run"), "--no-export"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--instances" in err and ">= 24" in err
    assert not (tmp_path / "run").exists()


def test_bench_ndf_designs_needs_two_weight_folders(tmp_path, capsys):
    rc = cli.main(["bench", "ndf-designs", "--weights", f"a={tmp_path}"])
    assert rc == 2
    assert "weight files" in capsys.readouterr().err  # an empty folder is not a design


def test_train_ndf_design_choices_are_the_training_designs():
    from nodtamp.ndf.training_run import DESIGNS

    action = next(a for a in cli.build_parser()._subparsers._group_actions[0].choices["train-ndf"]._actions
                  if a.dest == "design")
    assert tuple(action.choices) == DESIGNS


def test_campaign_list_shows_every_cell_and_refuses_another_commits_folder(tmp_path, capsys):
    from nodtamp.campaign import full_run_cells

    assert cli.main(["campaign", "--list", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(full_run_cells()) and out[0].endswith("MugPicking_ours.jsonl")
    (tmp_path / "COMMIT").write_text("0000000\n")
    assert cli.main(["campaign", "--out", str(tmp_path), "--allow-dirty"]) == 2
    assert "ran at 0000000" in capsys.readouterr().err
