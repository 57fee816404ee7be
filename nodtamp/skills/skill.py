"""Skills with NDF-feature constraints (paper Sec. 3.3 and 4.1): ``Constraint``, ``Skill`` and extraction.

Hand-object (a pick of object o): the demo's TCP trajectory becomes the feature trajectory
``z_i = psi(T_world_ee[i] | P_o)`` on the gripper query points, with o's category NDF.

Object-object (held object o' onto target o): a query frame q sits on o' -- the centroid frame of o's
recorded cloud at grasp time (identity rotation at its mean, the appendix's reference frame) -- and moves
rigidly with the hand, ``T_world_q[i] = T_world_ee[i] @ T_ee_q``; the feature trajectory is
``z_i = psi(T_world_q[i] | P_o)`` with the target's category NDF, evaluated on points of o' (expressed in
q, restricted to the part of o' near the target at release, where the constraint lives), and
``z_q = psi(T_world_q | P_o')`` with o''s category NDF pins the query frame to the held object's shape.

Constraints: a pick adds ``(gripper, o)``; an object-object skill needs ``(gripper, o')`` (the grasp the
demo used, so picks and places of different demos can be compared in NDF space), adds ``(o', o)`` and
removes ``(gripper, o')``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, transform_points
from nodtamp.ndf import NDFModel, descriptor, gripper_query_points, object_query_points
from nodtamp.ndf.descriptor import centroid_frame, contact_region_points
from nodtamp.perception import PointCloud
from nodtamp.skills.demo import Demo
from nodtamp.skills.modes import GRIPPER, HAND_OBJECT, OBJECT_OBJECT
from nodtamp.skills.segmentation import DEFAULT_HORIZON, Segment

__all__ = [
    "Constraint",
    "ModelProvider",
    "default_model_provider",
    "Skill",
    "SkillConfig",
    "extract_skill",
    "model_fingerprint",
    "resolve_model",
]

ModelProvider = Callable[[str], NDFModel]


@dataclass(frozen=True)
class SkillConfig:
    """How skills are extracted from demos (all part of the feature cache key).

    horizon: rows kept before each switch; n_query_points: object query points of object-object skills;
    n_gripper_points: gripper query points of hand-object skills; contact_radius: metres, the part of the
    held object within this distance of the target at release gives the object-object query points
    (None: the whole held object); seed: query point sampling.
    """

    horizon: int | None = DEFAULT_HORIZON
    n_query_points: int = 200
    n_gripper_points: int = 200
    contact_radius: float | None = 0.05
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class Constraint:
    """A relation between two things, ``pair = (a, b)`` (``("gripper", "mug")``, ``("mug", "cabinet")``):
    the NDF feature ``z`` (Q*D,) of a's frame (the TCP, or the query frame on a held object) described by
    the NDF of ``category`` (b's category) conditioned on b's cloud.

    ``distance`` compares two constraints of the same NDF category (Euclidean, in [0, 2]).
    """

    pair: tuple[str, str]
    z: np.ndarray
    category: str

    def distance(self, other: Constraint) -> float:
        if self.category != other.category or self.z.shape != other.z.shape:
            raise InvalidInputError(
                "constraint",
                f"{other.pair} ({other.category}, {other.z.shape})",
                f"a feature of the NDF category and size of {self.pair} ({self.category}, {self.z.shape})",
            )
        return float(np.linalg.norm(self.z - other.z))


@dataclass(frozen=True, eq=False)
class Skill:
    """One demonstrated skill ⟨name, params, pre, eff, traj⟩.

    Fields:
        name: skill type (``pick``, ``place``, ``insert``, ``hang``); label: demo-specific name
            (``mug_handle_pick``); demo: the demo it came from.
        params: the skill's objects, ``(o,)`` for hand-object, ``(held, target)`` for object-object;
            their recorded clouds are ``clouds`` and categories ``categories``.
        pre / eff: required / added constraints; removes: pairs the skill deletes.
        traj: (K, 4, 4) demo TCP poses T_world_ee (the trimmed segment).
        mode: ``hand-object`` / ``object-object``.
        features: (K, Q*D) the feature trajectory Z_tau; query_points: (Q, 3) the query points in the
            query frame (TCP frame for hand-object, q on the held object for object-object);
            feature_category: the NDF category Z is conditioned on.
        z_q: (Q'*D',) object-object only: psi(T_world_q | P_held) on ``query_points_q`` (Q', 3).
        T_ee_query: (4, 4) object-object only: the query frame in the TCP frame during the demo.
        T_world_query: (K, 4, 4) object-object only: the demo's query frame trajectory.
        T_world_query0: (4, 4) object-object only: the query frame where z_q was taken (held object on the
            table, before the grasp).
        segment: where in the demo the skill came from.
    """

    name: str
    params: tuple[str, ...]
    pre: tuple[Constraint, ...]
    eff: tuple[Constraint, ...]
    traj: np.ndarray
    mode: str
    clouds: Mapping[str, PointCloud]
    categories: Mapping[str, str]
    features: np.ndarray
    query_points: np.ndarray
    feature_category: str
    label: str
    demo: str
    segment: Segment
    removes: tuple[tuple[str, str], ...] = ()
    z_q: np.ndarray | None = None
    query_points_q: np.ndarray | None = None
    T_ee_query: np.ndarray | None = None
    T_world_query: np.ndarray | None = None
    T_world_query0: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def held(self) -> str | None:
        """The in-hand object of an object-object skill."""
        return self.params[0] if self.mode == OBJECT_OBJECT else None

    @property
    def target(self) -> str:
        """The object the trajectory is adapted to (the picked object or the receptacle)."""
        return self.params[-1]

    def __repr__(self) -> str:
        return (
            f"Skill({self.name!r}, label={self.label!r}, params={self.params}, mode={self.mode!r}, "
            f"K={len(self.traj)})"
        )


# ----------------------------------------------------------------------------------------------- models


def model_fingerprint(model: NDFModel) -> str:
    """sha256 of a model's architecture and weights (what the cached features depend on)."""
    h = hashlib.sha256(repr(sorted(model.cfg.to_dict().items())).encode())
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def default_model_provider(category: str) -> NDFModel:
    """The shipped trained NDF of ``category`` (``nodtamp.ndf.load_model``)."""
    from nodtamp.ndf import load_model

    return load_model(category)


def resolve_model(provider: ModelProvider, category: str, needed_by: str = "") -> NDFModel:
    """``provider(category)``; a missing category is an ``UnknownNameError`` listing the trained ones."""
    try:
        return provider(category)
    except UnknownNameError as e:
        from nodtamp.ndf.weights import available_categories

        valid = e.valid if e.valid else available_categories()
        kind = f"NDF category with trained weights{' (needed by ' + needed_by + ')' if needed_by else ''}"
        raise UnknownNameError(kind, category, valid) from e


# ----------------------------------------------------------------------------------------------- extraction


def _category(demo: Demo, name: str) -> str:
    cat = demo.clouds[name].category
    if not cat:
        raise InvalidInputError(f"category of object {name!r} in demo {demo.name!r}", "''", "a category name")
    return cat


def compute_arrays(
    demo: Demo, seg: Segment, provider: ModelProvider, cfg: SkillConfig
) -> dict[str, np.ndarray]:
    """The NDF features of one segment (the expensive, cached part of a skill)."""
    s = demo.steps
    traj = np.asarray(s.T_world_ee[seg.start : seg.end], dtype=float)
    if seg.mode == HAND_OBJECT:
        (obj,) = seg.objects
        cat = _category(demo, obj)
        model = resolve_model(provider, cat, seg.label)
        P = np.asarray(demo.clouds[obj].points, dtype=float)
        qp = gripper_query_points(cfg.n_gripper_points, seed=cfg.seed)
        Z = descriptor(model, P, traj, qp)
        return {"features": Z.astype(np.float32), "query_points": qp}
    held, target = seg.objects
    cat_h, cat_t = _category(demo, held), _category(demo, target)
    model_t = resolve_model(provider, cat_t, seg.label)
    model_h = resolve_model(provider, cat_h, seg.label)
    P_h = np.asarray(demo.clouds[held].points, dtype=float)
    P_t = np.asarray(demo.clouds[target].points, dtype=float)
    T_grasp = np.asarray(s.T_world_ee[seg.grasp_row - 1], dtype=float)  # the pick's last pose
    T_q0 = centroid_frame(P_h)
    T_ee_q = invert_pose(T_grasp) @ T_q0
    T_wq = traj @ T_ee_q
    # Held object's points where it is let go, those near the target give the query points.
    P_h_release = transform_points(T_wq[-1] @ invert_pose(T_q0), P_h)
    region = (
        P_h_release
        if cfg.contact_radius is None
        else contact_region_points(P_h_release, P_t, cfg.contact_radius)
    )
    qp = object_query_points(region, T_wq[-1], cfg.n_query_points, seed=cfg.seed)
    Z = descriptor(model_t, P_t, T_wq, qp)
    qp_q = object_query_points(P_h, T_q0, cfg.n_query_points, seed=cfg.seed + 1)
    z_q = descriptor(model_h, P_h, T_q0, qp_q)
    z_grasp = descriptor(model_h, P_h, T_grasp, gripper_query_points(cfg.n_gripper_points, seed=cfg.seed))
    return {
        "features": Z.astype(np.float32),
        "query_points": qp,
        "z_q": z_q.astype(np.float32),
        "query_points_q": qp_q,
        "z_grasp": z_grasp.astype(np.float32),
        "T_ee_query": T_ee_q,
        "T_world_query0": T_q0,
    }


def build_skill(demo: Demo, seg: Segment, arrays: Mapping[str, np.ndarray]) -> Skill:
    """A ``Skill`` from its segment and its (computed or cached) feature arrays."""
    s = demo.steps
    traj = np.asarray(s.T_world_ee[seg.start : seg.end], dtype=float)
    cats = {n: _category(demo, n) for n in seg.objects}
    clouds = {n: demo.clouds[n] for n in seg.objects}
    Z = np.asarray(arrays["features"], dtype=np.float32)
    # Fields every skill has; the mode-specific constraints and query-frame data are added below.
    common = dict(name=seg.name, params=seg.objects, traj=traj, mode=seg.mode, clouds=clouds, categories=cats,
                  features=Z, query_points=np.asarray(arrays["query_points"]), label=seg.label, demo=seg.demo,
                  segment=seg)
    if seg.mode == HAND_OBJECT:
        (obj,) = seg.objects
        return Skill(**common, pre=(), eff=(Constraint((GRIPPER, obj), Z[-1], cats[obj]),),
                     feature_category=cats[obj])
    held, target = seg.objects
    T_ee_q = np.asarray(arrays["T_ee_query"], dtype=float)
    return Skill(
        **common,
        pre=(Constraint((GRIPPER, held), np.asarray(arrays["z_grasp"], dtype=np.float32), cats[held]),),
        eff=(Constraint((held, target), Z[-1], cats[target]),),
        feature_category=cats[target],
        removes=((GRIPPER, held),),
        z_q=np.asarray(arrays["z_q"], dtype=np.float32),
        query_points_q=np.asarray(arrays["query_points_q"]),
        T_ee_query=T_ee_q,
        T_world_query=traj @ T_ee_q,
        T_world_query0=np.asarray(arrays["T_world_query0"], dtype=float),
    )


def extract_skill(demo: Demo, seg: Segment, provider: ModelProvider, cfg: SkillConfig | None = None) -> Skill:
    """Features + skill record for one segment (no caching; see ``SkillLibrary``)."""
    return build_skill(demo, seg, compute_arrays(demo, seg, provider, cfg or SkillConfig()))
