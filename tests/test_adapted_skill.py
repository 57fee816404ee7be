"""nodtamp.skills.adapted_skill: the settings record checks its values; the result record summarises the
corrections as JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.skills.adapted_skill import REFERENCES, AdaptedSkill, AdaptSettings
from nodtamp.skills.corrections import Correction, CorrectionLog, Corrections


def test_settings_name_the_valid_choices_of_a_bad_value():
    assert AdaptSettings().corrections == Corrections() and AdaptSettings().reference in REFERENCES
    with pytest.raises(UnknownNameError, match="batched"):
        AdaptSettings(mode="parallel")
    with pytest.raises(UnknownNameError, match="centroid"):
        AdaptSettings(reference="icp")
    with pytest.raises(TypeError):
        AdaptSettings(dof="full")  # the pose family is the upright prior's: Corrections(upright_prior=...)
    with pytest.raises(InvalidInputError):
        AdaptSettings(corrections="off")
    with pytest.raises(InvalidInputError):
        AdaptSettings(tilt_weight=-1.0)
    with pytest.raises(InvalidInputError):
        AdaptSettings(n_starts=0)
    assert AdaptSettings(refine_iters=None).refine_iters is None


def test_an_adapted_skill_summarises_what_fired_and_the_figures_it_recorded():
    log = CorrectionLog(Corrections())
    log.fired(Correction.GRASP_CHECK, field_mismatch_m=0.004)
    log.taken(Correction.CONTACT_SHIFT, shift_m=np.float32(0.002))
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[-1, :3, 3] = (0.1, 0.2, 0.3)
    a = AdaptedSkill(skill=None, bindings={}, T_world_ee=T, losses=np.zeros(3), constraints={}, seconds=0.1,
                     mode="batched", corrections_used=log.uses())
    np.testing.assert_array_equal(a.T_world_grasp, T[-1])
    used, detail = a.corrections_summary(), a.corrections_detail()
    assert used["grasp_check"] == {"fired": True, "taken": False}
    assert used["contact_shift"] == {"fired": True, "taken": True}
    assert not used["held_registration"]["fired"]
    assert detail == {"contact_shift": {"shift_m": pytest.approx(0.002)}, "grasp_check": {"field_mismatch_m": 0.004}}
    assert json.loads(json.dumps(used)) == used and json.loads(json.dumps(detail)) == detail
