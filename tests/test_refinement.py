"""The records of a refinement: the settings' defaults are the paper's planning, the result its steps."""

from __future__ import annotations

from nodtamp.planning.refinement import Refinement, RefineSettings
from nodtamp.planning.step_failure import RefineFailure, StepFailure


def test_the_default_settings_try_no_correction_outside_the_paper():
    s = RefineSettings()
    assert s.next_minimum_tries == 0 and not s.turn_lookahead and not s.sweep_reorders
    assert s.plan_motion and s.sweep_check


def test_a_refinement_keeps_the_steps_before_its_failure():
    f = StepFailure(RefineFailure.SWEEP, "the adapted set-points sweep the arm into mug_1", "pick mug_0", "p",
                    obstacles=("mug_1",), cut_short=True)
    r = Refinement((), f)
    assert r.steps == () and r.failure.movable and r.failure.obstacles == ("mug_1",) and r.failure.cut_short
