"""Why a step of a bound skeleton could not be refined: the reason, and the record of the failed step."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

__all__ = ["RefineFailure", "StepFailure"]


class RefineFailure(enum.Enum):
    """Why a step of a bound skeleton could not be refined."""

    ADAPTATION = "adaptation"  # the adaptation of the chosen demo raised AdaptationError
    NO_IK_PRE_POSE = "no_ik_pre_pose"  # no joints reach any pre-pose (joint-space straight lines)
    NO_PATH = "no_path"  # the motion planner found no way to any pre-pose
    OUT_OF_REACH = "out_of_reach"  # IK loses the approach, the set-points or the retreat
    SWEEP = "sweep"  # the tracked set-points sweep the arm into another object


@dataclass(frozen=True)
class StepFailure:
    """The step that failed: ``action`` (a skeleton action), the chosen demo's ``label``, the ``reason``
    and the ``message`` logged for it; ``obstacles``: the objects a sweep hit; ``cut_short``: the step was
    given up before its next minima were tried (``RefineSettings.sweep_reorders``)."""

    reason: RefineFailure
    message: str
    action: Any
    label: str
    obstacles: tuple[str, ...] = ()
    cut_short: bool = False

    @property
    def movable(self) -> bool:
        """The failure may go away in another order of the same actions (a neighbour in the way of the
        set-points may be moved first): the action need not be blocked."""
        return self.reason is RefineFailure.SWEEP
