"""Skills from demonstrations: segmentation, NDF-feature constraints, the library, adaptation (Alg. 1)."""

from __future__ import annotations

from nodtamp.skills.adaptation import (
    AdaptationError,
    AdaptedSkill,
    AdaptSettings,
    adapt_sequence,
    adapt_skill,
    grasp_relation,
)
from nodtamp.skills.library import SkillLibrary
from nodtamp.skills.segmentation import (
    DEFAULT_HORIZON,
    HAND_OBJECT,
    OBJECT_OBJECT,
    Segment,
    read_demo,
    segment_demo,
    validate_demo,
)
from nodtamp.skills.skill import (
    GRIPPER,
    Constraint,
    Skill,
    SkillConfig,
    default_model_provider,
    extract_skill,
    model_fingerprint,
)

__all__ = [
    "DEFAULT_HORIZON",
    "GRIPPER",
    "HAND_OBJECT",
    "OBJECT_OBJECT",
    "AdaptSettings",
    "AdaptationError",
    "AdaptedSkill",
    "Constraint",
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
