"""Report: tables and plots from trial lines (the rows are what `nodtamp eval` writes)."""

from __future__ import annotations

import json

import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.report import PAPER_TABLE, build_report, first_binding, update_results_block


def _row(task, method, seed, success, noise=0.0):
    return {
        "task": task, "method": method, "seed": seed, "noise_cm": noise, "success": success,
        "status": "SOLVED", "failure_stage": None if success else "execution", "trajectory_poses": 40 + seed,
        "timings": {"perception": 0.3, "skeleton": 0.5, "reasoning": 0.01, "adaptation": 8.0 + seed,
                    "motion": 1.0, "planning_total": 10.0 + seed, "execution": 20.0},
        "cost_tables": [{"step_from": 0, "step_to": 1, "rows": ["mug_handle_pick", "mug_rim_pick"],
                         "cols": ["mug_cabinet_insert", "mug_bin_place"], "costs": [[0.0, 1.3], [1.3, 0.0]]}],
    }


def test_report_figures_and_files(tmp_path):
    rows = [_row("TableClearHard", "ours", s, s != 1) for s in range(4)]
    rows += [_row("TableClearHard", "o-sr", s, s == 0) for s in range(4)]
    good = ("binding: pick mug_0 <- mug_handle_pick, insert mug_0 cabinet <- mug_cabinet_insert, "
            "pick mug_1 <- mug_rim_pick, place mug_1 bin <- mug_bin_place (cost 0.000)")
    swapped = good.replace("handle_pick", "X").replace("rim_pick", "handle_pick").replace("X", "rim_pick")
    for r in rows:
        r["messages"] = ["skeleton 1: ...", good if r["method"] == "ours" or r["seed"] == 0 else swapped]
    stage1 = "problems/tool_hang_stage1.pddl"
    rows += [_row(stage1, "ours", s, s < 3 - round(n * 20), n) for n in (0.0, 0.05) for s in range(3)]
    rows += [_row(stage1, "mimicgen+", s, False) for s in range(3)]  # the sweep is of ours only
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    (res / "dup.jsonl").write_text(json.dumps(rows[0]) + "\n")  # a trial in two files counts once
    figs = build_report(res, tmp_path / "docs" / "RESULTS.md", tmp_path / "r.json", command="nodtamp report x")
    assert figs["success"]["TableClearHard"] == {"ours": 0.75, "o-sr": 0.25}
    assert figs["trials"]["TableClearHard"]["ours"] == 4
    assert figs["noise"] == {"0": 1.0, "0.05": pytest.approx(2 / 3)}
    assert figs["runtime"]["planning_total"] == pytest.approx(11.0, abs=1.0)
    assert figs["pairing"] == {"ours": {"paired": 4, "trials": 4}, "o-sr": {"paired": 1, "trials": 4}}
    md = (tmp_path / "docs" / "RESULTS.md").read_text()
    assert f"({PAPER_TABLE['TableClearHard']['ours']:.2f})" in md and "nodtamp report x" in md
    # Provenance: the duplicate in dup.jsonl is not counted, so only a.jsonl fills cells.
    assert "| a.jsonl | TableClearHard | ours | 0 | 4 | ? |" in md and "| dup.jsonl |" not in md
    for png in ("time_vs_length.png", "success_vs_noise.png", "compatibility_heatmap.png"):
        assert (tmp_path / "docs" / png).stat().st_size > 1000
    assert json.loads((tmp_path / "r.json").read_text()) == json.loads(json.dumps(figs))


def test_first_binding_parses_the_solve_message():
    msg = "binding: pick mug <- mug_handle_pick, insert mug cabinet <- mug_cabinet_insert (cost 0.123)"
    assert first_binding(["skeleton 1: pick mug", msg, "binding: pick mug <- other"]) == {
        "pick mug": "mug_handle_pick", "insert mug cabinet": "mug_cabinet_insert"
    }
    assert first_binding(["no skeleton"]) == {}


def test_empty_results_folder(tmp_path):
    with pytest.raises(InvalidInputError, match="jsonl"):
        build_report(tmp_path, tmp_path / "R.md")


def test_ours_paper_row_and_correction_use(tmp_path):
    def use(fired, taken):
        return {"fired": fired, "taken": taken}

    used = [
        {"action": "pick mug_0", "label": "mug_handle_pick",
         "corrections": {"grasp_check": use(True, True), "contact_shift": use(True, False)}},
        {"action": "insert mug_0 cabinet", "label": "mug_cabinet_insert",
         "corrections": {"grasp_check": use(False, False), "contact_shift": use(False, False)}},
    ]
    rows = [{**_row("TableClearHard", "ours", s, True), "corrections_used": used} for s in range(2)]
    rows += [_row("TableClearHard", "ours-paper", s, s == 0) for s in range(2)]  # a line without corrections_used
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    figs = build_report(res, tmp_path / "RESULTS.md")
    assert figs["success"]["TableClearHard"] == {"ours-paper": 0.5, "ours": 1.0}
    md = (tmp_path / "RESULTS.md").read_text()
    assert "| task | ours-paper | ours |" in md
    assert figs["corrections"] == {"TableClearHard": {"ours": {
        "contact_shift": {"fired": 0.5, "taken": 0.0, "skills": 4},
        "grasp_check": {"fired": 0.5, "taken": 0.5, "skills": 4},
    }}}
    assert "| TableClearHard | ours | grasp_check | 0.50 | 0.50 | 4 |" in md


def test_readme_results_block_is_rewritten(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# nodtamp\n\n<!-- results:start -->\nold table\n<!-- results:end -->\n\nmore text\n")
    figures = {"success": {"MugPicking": {"ours": 0.85, "ours-paper": 0.5}, "custom.pddl": {"ours": 1.0}},
               "trials": {"MugPicking": {"ours": 20, "ours-paper": 20}, "custom.pddl": {"ours": 4}}}
    (tmp_path / "results.json").write_text(json.dumps(figures))
    update_results_block(readme, tmp_path / "results.json")
    text = readme.read_text()
    assert "old table" not in text and text.startswith("# nodtamp\n\n<!-- results:start -->\n`nodtamp eval`")
    assert text.endswith("<!-- results:end -->\n\nmore text\n")
    assert "| method | MugPicking |" in text
    assert "| ours | 17/20 |\n| *paper: NOD-TAMP, Table 2* | 0.85 |\n| ours-paper | 10/20 |" in text
    assert "- `custom`: ours 4/4" in text
    assert update_results_block(readme, figures).read_text() == text  # the same figures: the same file
    with pytest.raises(InvalidInputError, match="results:start"):
        update_results_block(tmp_path / "results.json", figures)


def test_build_report_writes_the_readme_block(tmp_path):
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text(json.dumps(_row("MugPicking", "ours", 0, True)) + "\n")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- results:start -->\n<!-- results:end -->\n")
    build_report(res, tmp_path / "docs" / "RESULTS.md", readme=readme)
    assert "| method | MugPicking |\n|---|---|\n| ours | 1/1 |" in readme.read_text()
