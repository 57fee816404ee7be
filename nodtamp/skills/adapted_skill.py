"""The records of adaptation (Algorithm 1): its settings (:class:`AdaptSettings`), its result for one skill
(:class:`AdaptedSkill`) and the error of a skill that cannot be adapted (:class:`AdaptationError`).
:func:`nodtamp.skills.adaptation.adapt_skill` makes them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.ndf import REFINERS, TRAJECTORY_MODES
from nodtamp.skills.corrections import Corrections, CorrectionUse
from nodtamp.skills.skill import Skill

__all__ = ["REFERENCES", "AdaptSettings", "AdaptationError", "AdaptedSkill", "ConstraintState"]

REFERENCES = ("centroid", "registration")

ConstraintState = dict[tuple[str, str], np.ndarray]


class AdaptationError(NodTampError):
    """A skill cannot be adapted in this state (e.g. an object-object skill without a held object)."""


@dataclass(frozen=True)
class AdaptSettings:
    """ndf-optimize settings: ``mode`` batched / sequential; random starts, iterations of the random-start
    solves and of the trajectory refinement; ``seed`` for the random starts. ``refiner``: the trajectory
    refinement's optimiser, ``gauss_newton`` (default) or ``adam`` (see :func:`nodtamp.ndf.adapt_trajectory`);
    ``refine_iters`` None takes that refiner's default number of steps.

    ``corrections``: the steps outside the paper, each on or off (:class:`~nodtamp.skills.corrections.Corrections`;
    all on by default, ``Corrections.off()`` for the paper's method). Its upright prior makes the pose
    search ``xyz_yaw`` (only translations and rotations about the world z axis of the demo poses), off
    ``se3`` (the full pose). ``tilt_weight`` (upright prior only): ``None`` keeps the trajectory
    refinement in the restricted family; a number makes it a full SE(3) refinement with that weight on
    the squared tilt change (rad^2, added to the descriptor distance).

    ``reference``: where the ``xyz_yaw`` search starts from -- ``centroid`` (demo poses shifted by the
    difference of the cloud means, every heading tried) or ``registration`` (demo poses moved by the
    rigid registration of the demo cloud onto the observed one); with ``registration`` the answer stays
    within ``yaw_window_deg`` of the registered heading (a bound on the result, not only on the starts).
    """

    mode: str = "batched"
    n_starts: int = 16
    iters: int = 300
    refine_iters: int | None = None
    refiner: str = "gauss_newton"
    seed: int = 0
    tilt_weight: float | None = None
    reference: str = "centroid"
    yaw_window_deg: float = 45.0
    corrections: Corrections = Corrections()

    def __post_init__(self) -> None:
        if self.mode not in TRAJECTORY_MODES:
            raise UnknownNameError("trajectory mode", self.mode, TRAJECTORY_MODES)
        if self.reference not in REFERENCES:
            raise UnknownNameError("adaptation reference", self.reference, REFERENCES)
        if not isinstance(self.corrections, Corrections):
            raise InvalidInputError("corrections", self.corrections, "a nodtamp.skills.Corrections")
        if self.tilt_weight is not None and not float(self.tilt_weight) >= 0:
            raise InvalidInputError("tilt_weight", self.tilt_weight, "None or a number >= 0")
        if self.refiner not in REFINERS:
            raise UnknownNameError("pose refiner", self.refiner, REFINERS)
        for k in ("n_starts", "iters", "refine_iters"):
            v = getattr(self, k)
            if (v is not None or k != "refine_iters") and int(v) < 1:
                raise InvalidInputError(k, v, "an integer >= 1" + (" or None" if k == "refine_iters" else ""))


@dataclass(frozen=True, eq=False)
class AdaptedSkill:
    """One adapted skill.

    Fields:
        skill: the demo skill; bindings: skill parameter -> scene object name.
        T_world_ee: (K, 4, 4) TCP set-points; losses: (K,) final descriptor distances of the trajectory.
        T_world_query: (K, 4, 4) object-object: the adapted query frame trajectory (on the held object).
        T_world_query0: (4, 4) object-object: the query frame on the observed held object (from z_q);
            query_loss its descriptor distance.
        T_ee_query: (4, 4) object-object: the query frame in the TCP frame the held constraint implies.
        constraints: the accumulated constraints after this skill (``(object, "gripper") -> T_obj_ee``).
        seconds: wall time; mode: batched / sequential.
        meta: what the corrections computed (e.g. ``contact_shift_m``, ``grasp_registration``,
            ``target_heading``: see :mod:`nodtamp.skills.grasp_correction` and
            :mod:`nodtamp.skills.placement_correction`).
        corrections_used: one record per enabled correction: whether it fired and was taken.
    """

    skill: Skill
    bindings: dict[str, str]
    T_world_ee: np.ndarray
    losses: np.ndarray
    constraints: ConstraintState
    seconds: float
    mode: str
    T_world_query: np.ndarray | None = None
    T_world_query0: np.ndarray | None = None
    T_ee_query: np.ndarray | None = None
    query_loss: float | None = None
    meta: dict = field(default_factory=dict)
    corrections_used: tuple[CorrectionUse, ...] = ()

    @property
    def T_world_grasp(self) -> np.ndarray:
        """The last TCP pose (the grasp of a pick, the release pose of a place)."""
        return self.T_world_ee[-1]

    def corrections_summary(self) -> dict[str, dict[str, bool]]:
        """JSON-able: enabled correction name -> ``{"fired": bool, "taken": bool}``."""
        return {str(u.name): {"fired": bool(u.fired), "taken": bool(u.taken)} for u in self.corrections_used}

    def corrections_detail(self) -> dict[str, dict[str, float]]:
        """JSON-able: correction name -> the figures it recorded (``CorrectionUse.detail``, SI units as
        named), for the corrections that recorded any."""
        return {str(u.name): {k: float(v) for k, v in u.detail.items()} for u in self.corrections_used if u.detail}
