"""Evaluation trials: a real MugPicking trial as a JSONL line, resume, the Ray executor, bad names."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.evaluate import DEV_SEEDS, REPORT_SEEDS, problem_path, read_results, run_trials, seed_split, trial_seeds

# What a trial's outcome is, whichever executor ran it (timings and the commit aside).
OUTCOME = ("task", "problem", "method", "seed", "noise_cm", "objects", "status", "success", "failure_stage",
           "skeleton", "chosen_demos", "trajectory_poses", "corrections_used")


@pytest.fixture(scope="module")
def local_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "r.jsonl"
    return out, run_trials("MugPicking", "ours", 1, out, seed=2, progress=False)


def test_trial_line_and_resume(local_trial):
    out, rows = local_trial
    (r,) = rows
    assert r["task"] == "MugPicking" and r["method"] == "ours" and r["seed"] == 2
    assert set(r) >= {"objects", "status", "success", "failure_stage", "skeleton", "chosen_demos", "timings"}
    assert r["skeleton"] == ["pick mug"]
    assert [(c["action"], c["label"]) for c in r["corrections_used"]] == [("pick mug", r["chosen_demos"][0])]
    assert r["objects"]["mug"].startswith("mug_test")
    assert (r["failure_stage"] is None) == r["success"]
    # What the execution did, per skill, from ground truth: the pick ran, the mug is in the hand and rose.
    (ex,) = r["execution"]
    assert r["success"] and ex["action"] == "pick mug" and ex["completed"]
    assert ex["held_after"] == "mug" and ex["moved_mm"]["mug"] > 50.0 and ex["tilt_after_deg"]["mug"] < 20.0
    assert 0.0 <= ex["max_tracking_mm"] < 20.0  # a free pick tracks its set-points
    # The split of the seed and the scene's layout rejections (the same scene the trial ran on).
    import nodtamp
    from nodtamp.tasks import make_scene

    assert r["split"] == "dev"
    scene = make_scene(nodtamp.load_problem(problem_path("MugPicking")), 2)
    assert r["layout_rejections"] == scene.meta["layout_rejections"] and r["layout_rejections"]["tries"] >= 1
    # A rerun finds the trial done and runs nothing; a truncated line (interrupted run) is ignored.
    with out.open("a") as f:
        f.write('{"task": "MugPick')
    again = run_trials("MugPicking", "ours", 1, out, seed=2, progress=False)
    assert [a["timings"] for a in again] == [r["timings"]]
    assert len(read_results(out)) == 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A local Ray head node started by the test (its own port and temp dir), stopped afterwards."""
    pytest.importorskip("ray", reason="the Ray executor needs nodtamp[ray]")
    ray_bin = Path(sys.executable).with_name("ray")
    port = _free_port()
    tmp = tmp_path_factory.mktemp("ray")
    cmd = [str(ray_bin if ray_bin.exists() else shutil.which("ray")), "start", "--head", f"--port={port}",
           "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={tmp}"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([cmd[0], "stop", "--force"], capture_output=True, timeout=120)


@pytest.mark.slow  # starts a Ray cluster: minutes on two cores (make test-slow)
def test_ray_executor_gives_the_local_results(local_trial, ray_cluster, tmp_path):
    _, (local,) = local_trial
    out = tmp_path / "ray.jsonl"
    (remote,) = run_trials("MugPicking", "ours", 1, out, seed=2, progress=False, ray=ray_cluster)
    assert {k: remote[k] for k in OUTCOME} == {k: local[k] for k in OUTCOME}
    # resume works the same way: nothing left to run, nothing sent to the cluster
    assert run_trials("MugPicking", "ours", 1, out, seed=2, progress=False, ray=ray_cluster) == [remote]


def test_ray_address_that_answers_nothing_is_a_clear_error(tmp_path):
    pytest.importorskip("ray", reason="the Ray executor needs nodtamp[ray]")
    import ray

    if ray.is_initialized():
        ray.shutdown()
    with pytest.raises(InvalidInputError, match="HOST:PORT"):
        run_trials("MugPicking", "ours", 1, tmp_path / "r.jsonl", seed=2, progress=False,
                   ray=f"127.0.0.1:{_free_port()}")
    with pytest.raises(InvalidInputError, match="HOST:PORT"):
        run_trials("MugPicking", "ours", 1, tmp_path / "r.jsonl", seed=2, progress=False, ray="no-port")


def test_bad_names():
    with pytest.raises(UnknownNameError, match="MugPicking"):
        problem_path("MugPickin")
    with pytest.raises(UnknownNameError, match="ours"):
        run_trials("MugPicking", "best", 1, "unused.jsonl")


def test_a_trial_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    # Fault injection into the real harness: building one seed's scene raises (as the MimicGen+ replay
    # once did on ToolHang, inside solve); that trial becomes an ERROR line, the other trial still runs.
    import nodtamp.evaluate as evaluate

    real_make_backend = evaluate._make_backend

    def make_scene_that_fails_on_seed_3(problem, seed, *a, **kw):
        if seed == 3:
            raise TypeError("injected failure")
        return real_make_backend(problem, seed, *a, **kw)

    monkeypatch.setattr(evaluate, "_make_backend", make_scene_that_fails_on_seed_3)
    out = tmp_path / "r.jsonl"
    rows = run_trials("MugPicking", "ours", 2, out, seed=2, progress=False)
    by_seed = {r["seed"]: r for r in rows}
    assert set(by_seed) == {2, 3}
    err = by_seed[3]
    assert err["status"] == "ERROR" and err["success"] is False and err["failure_stage"] == "error"
    assert err["messages"][0] == "error: TypeError: injected failure"
    assert "make_scene_that_fails_on_seed_3" in err["messages"][1]
    assert err["method"] == "ours" and err["timings"]["total"] >= 0 and err["layout_rejections"] is None
    assert by_seed[2]["status"] != "ERROR" and by_seed[2]["skeleton"] == ["pick mug"]
    # The recorded error is a finished trial: a rerun runs nothing.
    assert len(run_trials("MugPicking", "ours", 2, out, seed=2, progress=False)) == 2
    assert len(read_results(out)) == 2
    # The report reads a file with an ERROR line: the trial counts as a failure at stage "error".
    from nodtamp.report import build_report

    figures = build_report(tmp_path, out=tmp_path / "report" / "RESULTS.md")
    assert figures["trials"]["MugPicking"]["ours"] == 2
    assert "| error | 1 |" in (tmp_path / "report" / "RESULTS.md").read_text()


def test_a_solve_that_raises_closes_its_pybullet_client(monkeypatch):
    # The backend is built before solve; if solve raises there is no Solution to close it, so run_trial
    # must, or each crashed trial leaks one physics client in the worker process.
    import importlib

    import pybullet as p

    import nodtamp.evaluate as evaluate
    from nodtamp.evaluate import run_trial

    # importlib, not attribute access: the package's ``solve`` attribute is the function, not the module.
    solve_module = importlib.import_module("nodtamp.solve")

    opened = []
    real_make_backend = evaluate._make_backend

    def make_backend_and_remember(problem, seed, *a, **kw):
        backend = real_make_backend(problem, seed, *a, **kw)
        opened.append(backend)  # held here, so only an explicit close (not garbage collection) disconnects
        return backend

    def solve_that_raises(*a, **kw):
        raise RuntimeError("injected failure inside solve")

    monkeypatch.setattr(evaluate, "_make_backend", make_backend_and_remember)
    monkeypatch.setattr(solve_module, "solve", solve_that_raises)
    rec = run_trial("MugPicking", "ours", 0)
    assert rec["status"] == "ERROR" and "injected failure inside solve" in rec["messages"][0]
    assert len(opened) == 1 and not p.isConnected(physicsClientId=opened[0].world.client)


def test_an_object_no_camera_sees_fails_at_perception():
    from nodtamp.evaluate import FAILURE_STAGE

    assert FAILURE_STAGE["NOT_VISIBLE"] == "perception"


def test_ours_paper_trial_line(tmp_path):
    (r,) = run_trials("MugPicking", "ours-paper", 1, tmp_path / "p.jsonl", seed=2, progress=False)
    assert r["method"] == "ours-paper" and r["skeleton"] == ["pick mug"] and r["status"] != "ERROR", r["messages"]
    assert not any(c["taken"] for step in r["corrections_used"] for c in step["corrections"].values())


def test_seed_protocol_picks_and_guards_the_seeds():
    # Computing which seeds a split names runs nothing on them.
    assert DEV_SEEDS == range(0, 1000) and len(REPORT_SEEDS) == 20 and REPORT_SEEDS[0] == DEV_SEEDS[-1] + 1
    assert trial_seeds(3) == [0, 1, 2] and trial_seeds(2, "dev", 100) == [100, 101]
    assert trial_seeds(3, "report") == list(REPORT_SEEDS[:3]) and trial_seeds(20, "report") == list(REPORT_SEEDS)
    assert seed_split(DEV_SEEDS[-1]) == "dev" and seed_split(REPORT_SEEDS[-1]) == "report"
    # A development range that reaches into the report block is refused, naming the block and the way out.
    last_dev = DEV_SEEDS[-1]
    with pytest.raises(InvalidInputError, match=r"outside the report seeds .*split 'report'"):
        trial_seeds(5, "dev", last_dev - 2)
    assert trial_seeds(3, "dev", last_dev - 2)[-1] == last_dev
    with pytest.raises(InvalidInputError, match="no seed with split 'report'"):
        trial_seeds(3, "report", 0)
    with pytest.raises(InvalidInputError, match="at most 20"):
        trial_seeds(21, "report")
    with pytest.raises(InvalidInputError, match="trials"):
        trial_seeds(0)
    with pytest.raises(UnknownNameError, match="'report'"):
        trial_seeds(3, "test")


def test_run_trials_and_eval_refuse_dev_seeds_in_the_report_block(tmp_path, capsys):
    from nodtamp import cli

    out = tmp_path / "r.jsonl"
    with pytest.raises(InvalidInputError, match="report seeds"):
        run_trials("MugPicking", "ours", 4, out, seed=DEV_SEEDS[-1] - 1, progress=False)
    assert not out.exists()  # refused before any trial ran
    args = ["eval", "--task", "MugPicking", "--trials", "4", "--seed", str(DEV_SEEDS[-1] - 1), "--out", str(out)]
    assert cli.main(args) == 2 and "report seeds" in capsys.readouterr().err
    assert cli.main(["eval", "--task", "MugPicking", "--split", "report", "--seed", "0", "--out", str(out)]) == 2
    assert "no seed with split 'report'" in capsys.readouterr().err and not out.exists()


def test_ndf_weights_folder_is_checked_and_labels_its_own_column(tmp_path):
    from nodtamp.report import method_label

    with pytest.raises(InvalidInputError, match="weight files"):
        run_trials("MugPicking", "ours", 1, tmp_path / "r.jsonl", ndf_weights=str(tmp_path), progress=False)
    assert not (tmp_path / "r.jsonl").exists() or read_results(tmp_path / "r.jsonl") == []
    row = {"method": "ours-paper", "ndf_weights": "runs/weights-local"}
    assert method_label(row) == "ours-paper ndf=weights-local"
    assert method_label({"method": "ours-paper"}) == "ours-paper"


def test_a_trial_line_writes_numpy_values_as_plain_json():
    import json

    import numpy as np

    from nodtamp.evaluate import trial_json

    line = trial_json({"goal_details": {"stacked": {"holds": np.bool_(True), "gap_m": np.float32(0.5),
                                                    "com": np.array([1.0, 2.0])}}})
    assert json.loads(line) == {"goal_details": {"stacked": {"holds": True, "gap_m": 0.5, "com": [1.0, 2.0]}}}
    with pytest.raises(TypeError, match="object"):
        trial_json({"x": object()})
