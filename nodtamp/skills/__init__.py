"""Skills from demonstrations: the demo format, segmentation, NDF-feature constraints, the library,
adaptation (Alg. 1) and the corrections outside the paper.

The names below load on first use, so ``nodtamp.skills.modes`` / ``nodtamp.skills.demo`` stay light (no
torch) for the code that only needs the constraint names or the file format.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "AdaptationError": "adapted_skill",
    "AdaptedSkill": "adapted_skill",
    "AdaptSettings": "adapted_skill",
    "adapt_sequence": "adaptation",
    "adapt_skill": "adaptation",
    "grasp_relation": "adaptation",
    "Correction": "corrections",
    "Corrections": "corrections",
    "CorrectionUse": "corrections",
    "SkillLibrary": "library",
    "GRIPPER": "modes",
    "HAND_OBJECT": "modes",
    "OBJECT_OBJECT": "modes",
    "DEFAULT_HORIZON": "segmentation",
    "Segment": "segmentation",
    "read_demo": "segmentation",
    "segment_demo": "segmentation",
    "validate_demo": "segmentation",
    "Constraint": "skill",
    "Skill": "skill",
    "SkillConfig": "skill",
    "default_model_provider": "skill",
    "extract_skill": "skill",
    "model_fingerprint": "skill",
}

__all__ = [
    "AdaptSettings",
    "AdaptationError",
    "AdaptedSkill",
    "Constraint",
    "Correction",
    "CorrectionUse",
    "Corrections",
    "DEFAULT_HORIZON",
    "GRIPPER",
    "HAND_OBJECT",
    "OBJECT_OBJECT",
    "Segment",
    "Skill",
    "SkillConfig",
    "SkillLibrary",
    "adapt_sequence",
    "adapt_skill",
    "default_model_provider",
    "extract_skill",
    "grasp_relation",
    "model_fingerprint",
    "read_demo",
    "segment_demo",
    "validate_demo",
]

if TYPE_CHECKING:
    from nodtamp.skills.adaptation import adapt_sequence, adapt_skill, grasp_relation
    from nodtamp.skills.adapted_skill import AdaptationError, AdaptedSkill, AdaptSettings
    from nodtamp.skills.corrections import Correction, Corrections, CorrectionUse
    from nodtamp.skills.library import SkillLibrary
    from nodtamp.skills.modes import GRIPPER, HAND_OBJECT, OBJECT_OBJECT
    from nodtamp.skills.segmentation import DEFAULT_HORIZON, Segment, read_demo, segment_demo, validate_demo
    from nodtamp.skills.skill import (
        Constraint,
        Skill,
        SkillConfig,
        default_model_provider,
        extract_skill,
        model_fingerprint,
    )


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'nodtamp.skills' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"nodtamp.skills.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
