"""Report: tables and plots from trial lines (the rows are what `nodtamp eval` writes)."""

from __future__ import annotations

import json

import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.report import PAPER_TABLE, build_report, first_binding, results_table
from nodtamp.report_stats import cell_of, layout_rejection, seed_ranges, wilson_interval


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
    assert figs["noise"] == {stage1: {"0": 1.0, "0.05": pytest.approx(2 / 3)}}
    assert figs["runtime"]["planning_total"] == pytest.approx(11.0, abs=1.0)
    assert figs["pairing"] == {"ours": {"paired": 4, "trials": 4}, "o-sr": {"paired": 1, "trials": 4}}
    md = (tmp_path / "docs" / "RESULTS.md").read_text()
    assert f"({PAPER_TABLE['TableClearHard']['ours']:.2f})" in md and "nodtamp report x" in md
    # Provenance: the duplicate in dup.jsonl is not counted, so only a.jsonl fills cells.
    assert "| a.jsonl | TableClearHard | ours | 0 | 4 | dev 0-3 | ? |" in md and "| dup.jsonl |" not in md
    # Every rate has its Wilson interval and the seeds it came from; the JSON has ci95 and split.
    lo, hi = wilson_interval(3, 4)
    assert f"| TableClearHard | 0.25 (1/4 dev) [{wilson_interval(1, 4)[0]:.2f}, " in md
    # A problem outside the tasks has its own table, with the statuses its trials ended in.
    assert "| tool_hang_stage1 | 0.00 (0/3 dev) [" in md and "mimicgen+: SOLVED 3" in md
    # The exact command of every cell.
    cmd = "nodtamp eval --task TableClearHard --method o-sr --split dev --seed 0 --trials 4"
    assert f"{cmd} --out {res.as_posix()}/a.jsonl" in md
    assert f"0.75 (3/4 dev) [{lo:.2f}, {hi:.2f}] (0.80) |" in md
    assert figs["ci95"]["TableClearHard"]["ours"] == [pytest.approx(lo), pytest.approx(hi)]
    assert figs["split"]["TableClearHard"] == {"ours": "dev", "o-sr": "dev"} and "not_pooled" not in figs
    assert figs["noise_ci95"][stage1]["0"] == list(wilson_interval(3, 3))
    assert "| sigma (cm) | tool_hang_stage1 |" in md and "| 0.05 | 0.67 (2/3 dev) [" in md
    assert "replan" not in figs and "friction" not in figs  # no variant trials, no variant figures
    for png in ("time_vs_length.png", "success_vs_noise.png", "compatibility_heatmap.png", "success_by_method.png"):
        assert (tmp_path / "docs" / png).stat().st_size > 1000
    assert json.loads((tmp_path / "r.json").read_text()) == json.loads(json.dumps(figs))


def test_variants_of_ours_stand_beside_its_plain_cell(tmp_path):
    rows = [_row("ToolHang", "ours", s, s != 0) for s in range(4)]
    rows += [{**_row("ToolHang", "ours", s, True), "replan": 3} for s in range(4)]
    rows += [{**_row("ToolHang", "ours", s, s > 1), "grasp_mode": "friction"} for s in range(4)]
    rows += [{**_row("MugPicking", "ours", s, True), "grasp_mode": "friction"} for s in range(2)]
    rows += [_row("MugPicking", "ours", s, True) for s in range(2)]
    rows += [{**_row("ToolHang", "ours", s, False), "layouts": "reach"} for s in range(4)]
    rows += [{**_row("ToolHang", "ours", s, True), "replan": 3, "grasp_mode": "friction"} for s in range(4)]
    rows += [_row("TableClearHard", "ours", s, s < 2, n) for n in (0.0, 0.1) for s in range(4)]
    rows += [{**_row("problems/three_mugs.pddl", "ours", s, True), "replan": 3} for s in range(2)]  # no plain cell
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    figs = build_report(res, tmp_path / "R.md", tmp_path / "r.json")
    assert figs["replan"] == {"ToolHang": {"0": 0.75, "3": 1.0}}
    assert figs["friction"] == {"ToolHang": {"constraint": 0.75, "friction": 0.5},
                                "MugPicking": {"constraint": 1.0, "friction": 1.0}}
    assert figs["layouts"] == {"ToolHang": {"all": 0.75, "reach": 0.0}}
    assert figs["noise"] == {"TableClearHard": {"0": 0.5, "0.1": 0.5}}
    md = (tmp_path / "R.md").read_text()
    assert "| task | replan 0 | replan 3 | constraint grasps | friction grasps | all layouts | reach layouts |" in md
    assert "within 0.05 of the constraint on 1 of 2 tasks (not on ToolHang)" in md
    assert (tmp_path / "success_vs_noise.png").stat().st_size > 1000
    # The variants keep their own columns in the success table too; two settings at once are not a variant row.
    assert set(figs["success"]["ToolHang"]) == {"ours", "ours replan3", "ours friction", "ours reach-layouts",
                                                "ours replan3 friction"}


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
    # Closed loop: the in-hand check ran after the first trial's pick and retargeted the insertion.
    rows[0]["effect_checks"] = [
        {"step": 0, "action": "pick mug_0", "seen": True, "in_hand": {"shift_max_m": 0.004, "retargeted": True}},
        {"step": 1, "action": "insert mug_0 cabinet", "seen": True},
    ]
    rows += [_row("TableClearHard", "ours-paper", s, s == 0) for s in range(2)]  # a line without corrections_used
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    figs = build_report(res, tmp_path / "RESULTS.md")
    assert figs["success"]["TableClearHard"] == {"ours-paper": 0.5, "ours": 1.0}
    md = (tmp_path / "RESULTS.md").read_text()
    assert "| task | ours-paper | ours |" in md
    assert "| TableClearHard | 0.50 (1/2 dev) [" in md and "] (0.80) | 1.00 (2/2 dev)" in md  # the paper's method
    assert figs["corrections"] == {"TableClearHard": {"ours": {
        "contact_shift": {"fired": 0.5, "taken": 0.0, "skills": 4},
        # Both picks took the grasp check's grasp: 1.0 of the picks, 0.5 of all skills.
        "grasp_check": {"fired": 0.5, "taken": 0.5, "skills": 4, "picks": 2, "taken_on_picks": 1.0},
        "in_hand_registration": {"fired": 0.25, "taken": 0.25, "skills": 4},
    }}}
    assert "| contact_shift | grasp_check | in_hand_registration |" in md
    assert "| TableClearHard | ours | 4 | 1.00 of 2 | 0.00 / 0.50 | 0.50 / 0.50 | 0.25 / 0.25 |" in md


def test_build_report_writes_the_readme_block(tmp_path):
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text(json.dumps(_row("MugPicking", "ours", 0, True)) + "\n")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- results:start -->\n<!-- results:end -->\n")
    build_report(res, tmp_path / "docs" / "RESULTS.md", readme=readme)
    assert "| method | MugPicking |\n|---|---|\n| ours | 1/1 dev [0.21, 1.00] |" in readme.read_text()


def test_wilson_interval_matches_the_closed_form_values():
    # Known values (Wilson 1927; e.g. Brown, Cai & DasGupta 2001, Table 1 style): 17/20, 0/4, 4/4, 10/20.
    assert wilson_interval(17, 20) == (pytest.approx(0.6396, abs=1e-4), pytest.approx(0.9476, abs=1e-4))
    assert wilson_interval(0, 4) == (0.0, pytest.approx(0.4899, abs=1e-4))
    assert wilson_interval(4, 4) == (pytest.approx(0.5101, abs=1e-4), 1.0)
    lo, hi = wilson_interval(10, 20)
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.2993, abs=1e-4)
    with pytest.raises(InvalidInputError, match="successes"):
        wilson_interval(5, 4)
    with pytest.raises(InvalidInputError, match="trials >= 1"):
        wilson_interval(0, 0)


def test_a_cell_counts_one_split_and_names_what_it_left_out():
    # Trial lines carry their split; the lines marked "report" here use other seeds (no test touches a
    # report seed), which also shows that the recorded split, not the seed, decides.
    dev = [{"seed": s, "success": s % 2 == 0, "split": "dev"} for s in range(6)]
    report = [{"seed": 50 + i, "success": True, "split": "report"} for i in range(3)]
    cell = cell_of(dev + report)
    assert (cell.split, cell.successes, cell.trials, dict(cell.left_out)) == ("report", 3, 3, {"dev": 6})
    assert cell.text().startswith("1.00 (3/3 report; +6 dev not pooled) [")
    only_dev = cell_of(dev)
    assert (only_dev.split, only_dev.successes, only_dev.trials, dict(only_dev.left_out)) == ("dev", 3, 6, {})
    old = cell_of([{"seed": 4, "success": True}])  # a line from before the split field: its seed decides
    assert old.split == "dev" and old.seeds == (4,)
    assert cell_of([]) is None
    assert seed_ranges([5, 0, 1, 2, 7, 6, 100]) == "0-2, 5-7, 100"


def test_a_folder_mixing_splits_says_so(tmp_path):
    rows = [_row("MugPicking", "ours", s, True) for s in range(4)]
    rows += [{**_row("MugPicking", "ours", 50 + i, i == 0), "split": "report"} for i in range(2)]
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    figs = build_report(res, tmp_path / "RESULTS.md")
    assert figs["success"]["MugPicking"]["ours"] == 0.5 and figs["trials"]["MugPicking"]["ours"] == 2
    assert figs["split"]["MugPicking"]["ours"] == "report"
    assert figs["not_pooled"] == {"MugPicking": {"ours": {"dev": 4}}}
    md = (tmp_path / "RESULTS.md").read_text()
    assert "0.50 (1/2 report; +4 dev not pooled) [" in md and "count only the report seeds" in md
    assert "| a.jsonl | MugPicking | ours | 0 | 6 | dev 0-3; report (2) | ? |" in md
    # The README block marks only development cells.
    block = "\n".join(results_table(figs))
    assert "| ours | 1/2 [0.09, 0.91] |" in block


def test_layout_rejection_fractions_count_each_scene_once(tmp_path):
    def lr(tries, footprint, reach, approach):
        return {"tries": tries, "footprint": footprint, "reach": reach, "approach": approach, "other": 0}

    rows = [
        # Drawn with the approach check waived: another scene for the same seed, not counted.
        {**_row("TableClearHard", "ours reach-layouts", 0, True), "layouts": "reach",
         "layout_rejections": lr(5, 5, 0, 0)},
        {**_row("TableClearHard", "ours", 0, True), "layout_rejections": lr(10, 6, 1, 2)},
        {**_row("TableClearHard", "o-sr", 0, False), "layout_rejections": lr(10, 6, 1, 2)},  # same scene
        {**_row("TableClearHard", "ours", 1, True), "layout_rejections": lr(30, 20, 5, 4)},
        {**_row("MugPicking", "ours", 0, True), "layout_rejections": lr(1, 0, 0, 0)},
        {**_row("MugPicking", "ours", 1, False), "layout_rejections": None},  # a trial that raised
    ]
    rej = layout_rejection(rows)
    assert rej["TableClearHard"] == {"scenes": 2, "layouts": 40, "footprint": 26 / 40, "reach": 6 / 40,
                                     "approach": 6 / 40, "other": 0.0}
    assert rej["MugPicking"] == {"scenes": 1, "layouts": 1, "footprint": 0.0, "reach": 0.0, "approach": 0.0,
                                 "other": 0.0}
    res = tmp_path / "results"
    res.mkdir()
    (res / "a.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    figs = build_report(res, tmp_path / "RESULTS.md", tmp_path / "r.json")
    assert json.loads((tmp_path / "r.json").read_text())["layout_rejection"] == rej
    md = (tmp_path / "RESULTS.md").read_text()
    assert "| MugPicking | 1 | 1 | 0.00 | 0.00 | 0.00 | 0.00 |" in md
    assert "| TableClearHard | 2 | 40 | 0.65 | 0.15 | 0.15 | 0.00 |" in md
    assert figs["trials"]["TableClearHard"]["o-sr"] == 1


def test_execution_variants_are_their_own_columns():
    from nodtamp.report import _ordered_methods, method_label

    assert method_label({"method": "ours"}) == "ours"
    assert method_label({"method": "ours", "replan": 3}) == "ours replan3"
    assert method_label({"method": "ours", "replan": 0, "grasp_mode": "friction"}) == "ours friction"
    assert _ordered_methods({"ours replan3", "ours", "ours-paper", "mine"}) == ["ours-paper", "ours", "ours replan3"]
    # The paper's method with corrections added is a column of its own, beside it.
    assert _ordered_methods({"ours", "ours-paper+next_minimum", "ours-paper", "ndf++upright_prior"}) == [
        "ndf++upright_prior", "ours-paper", "ours-paper+next_minimum", "ours"]


def test_eval_command_names_every_setting_and_seed_run():
    from nodtamp.report import eval_command

    rows = [{**_row("ToolHang", "ours replan3 friction", s, True), "replan": 3, "grasp_mode": "friction",
             "split": "dev"} for s in (0, 1, 2, 7)]
    assert eval_command(rows, "res/x.jsonl") == (
        "nodtamp eval --task ToolHang --method ours --split dev --seed 0 --trials 3 --replan 3 --grasp friction "
        "--out res/x.jsonl; nodtamp eval --task ToolHang --method ours --split dev --seed 7 --trials 1 --replan 3 "
        "--grasp friction --out res/x.jsonl"
    )
    noisy = [{**_row("TableClearHard", "ours reach-layouts", 1000 + i, True, 0.1), "layouts": "reach",
              "split": "report"} for i in range(20)]
    assert eval_command(noisy, "f.jsonl") == ("nodtamp eval --task TableClearHard --method ours --split report "
                                              "--trials 20 --noise-cm 0.1 --layouts reach --out f.jsonl")


def test_the_readme_table_lists_ours_the_paper_and_ours_variants_before_the_baselines():
    figures = {"success": {"MugPicking": {"ours": 1.0, "ours replan3": 1.0, "o-sr": 0.5, "ours-paper": 0.5}},
               "trials": {"MugPicking": {"ours": 2, "ours replan3": 2, "o-sr": 2, "ours-paper": 2}}}
    rows = [line.split(" |")[0] for line in results_table(figures) if line.startswith("| ") and "method" not in line]
    assert rows == ["| ours", "| *paper: NOD-TAMP, Table 2*", "| ours replan3", "| ours-paper", "| o-sr"]
