"""Solve records: Solution.to_dict (with corrections_used), execute (with a backend's recording), timer."""

from __future__ import annotations

import contextlib
import dataclasses
import json
from types import SimpleNamespace

import pytest

from nodtamp.errors import InvalidInputError, NodTampError
from nodtamp.methods import METHODS
from nodtamp.plan import Plan, PlanStep, Solution, StageTimer, Status


class FakeAdapted:
    def __init__(self, summary, detail=None):
        self.summary, self.detail = summary, detail or {}

    def corrections_summary(self):
        return self.summary

    def corrections_detail(self):
        return self.detail


class FakeBackend:
    def __init__(self):
        self.executed, self.recorded, self.closed = [], [], False

    def execute(self, commands):
        self.executed.append(list(commands))
        return SimpleNamespace(success=True, messages=("goal reached",))

    def close(self):
        self.closed = True


class RecordingBackend(FakeBackend):
    @contextlib.contextmanager
    def recording(self, path, fps):
        self.recorded.append(("start", str(path), fps))
        try:
            yield
        finally:
            self.recorded.append(("save", str(path), fps))


GRASP = {"grasp_check": {"fired": True, "taken": False}}
DETAIL = {"grasp_check": {"field_mismatch_m": 0.004, "registration_mismatch_m": 0.005}}


def _solution(backend, status=Status.SOLVED):
    steps = (
        PlanStep("pick mug_0", "mug_handle_pick", FakeAdapted(GRASP, DETAIL), ("a", "b")),
        PlanStep("insert mug_0 cabinet", "mug_cabinet_insert", FakeAdapted({}), ("c",)),
    )
    skeleton = SimpleNamespace(actions=("pick mug_0", "insert mug_0 cabinet"))
    binding = SimpleNamespace(labels=("mug_handle_pick", "mug_cabinet_insert"), cost=0.5, tables=())
    plan = Plan(skeleton, binding, steps)
    return Solution(status, plan, {"perception": 0.1}, ("binding: ...",), METHODS["ours-paper"], 3, None, backend)


def test_to_dict_carries_corrections_used():
    sol = _solution(FakeBackend())
    d = sol.to_dict(SimpleNamespace(success=True, messages=("goal reached",)))
    json.dumps(d)
    assert d["method"] == "ours-paper" and d["status"] == "SOLVED" and d["success"] is True
    assert d["skeleton"] == ["pick mug_0", "insert mug_0 cabinet"]
    assert d["corrections_used"] == [
        {"action": "pick mug_0", "label": "mug_handle_pick", "corrections": GRASP, "detail": DETAIL},
        {"action": "insert mug_0 cabinet", "label": "mug_cabinet_insert", "corrections": {}, "detail": {}},
    ]
    no_plan = Solution(Status.NO_SKELETON, None, {}, ("no skeleton",), METHODS["ours"], 0)
    assert no_plan.to_dict()["corrections_used"] == [] and no_plan.skeleton == []


def test_execute_runs_the_commands_and_records_through_the_backend(tmp_path):
    backend = RecordingBackend()
    out = _solution(backend).execute(gif=tmp_path / "run.gif", gif_fps=5.0)
    assert out.success and backend.executed == [["a", "b", "c"]]
    assert backend.recorded == [("start", str(tmp_path / "run.gif"), 5.0), ("save", str(tmp_path / "run.gif"), 5.0)]
    plain = FakeBackend()
    assert _solution(plain).execute().success
    with pytest.raises(NodTampError, match="recording"):
        _solution(plain).execute(gif=tmp_path / "x.gif")
    with pytest.raises(NodTampError, match="MOTION_FAILED"):
        _solution(plain, Status.MOTION_FAILED).execute()
    sol = _solution(plain)
    sol.close()
    assert plain.closed


def test_execute_replan_runs_the_closed_loop_and_zero_stays_open_loop():
    backend = FakeBackend()
    calls = []

    def closed_loop(solution, replans):
        calls.append((solution, replans))
        return SimpleNamespace(success=True, messages=(), info={"replans": [{"step": 0, "action": "pick mug_0"}]})

    sol = dataclasses.replace(_solution(backend), closed_loop=closed_loop)
    assert sol.execute().success and backend.executed == [["a", "b", "c"]] and calls == []
    out = sol.execute(replan=3)
    assert calls == [(sol, 3)] and backend.executed == [["a", "b", "c"]]
    assert sol.to_dict(out)["replans"] == [{"step": 0, "action": "pick mug_0"}]
    assert sol.to_dict(SimpleNamespace(success=True, messages=()))["replans"] == []
    for bad in (-1, 1.5, True):
        with pytest.raises(InvalidInputError, match="replan"):
            sol.execute(replan=bad)
    with pytest.raises(NodTampError, match="closed_loop"):
        _solution(FakeBackend()).execute(replan=1)


def test_stage_timer_sums():
    t = StageTimer()
    t.add("motion", 1.0)
    t.add("motion", 0.5)
    t.add("adaptation", 2.0)
    assert t.t == {"motion": 1.5, "adaptation": 2.0}
