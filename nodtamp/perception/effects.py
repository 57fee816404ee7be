"""Perceived skill effects: is a skill's effect seen in the clouds and the robot's own state?

Closed-loop execution (:mod:`nodtamp.planning.replanning`) observes after every skill and asks here
whether the skill did what its PDDL effect says. Only perceived evidence is used -- segmented object
clouds (world frame, metres), the TCP pose and the gripper width the robot reports -- never a
simulator's ground truth:

* **held** (after a pick, :func:`check_held`): the fingers did not close on nothing (width above
  :data:`EMPTY_GRIPPER_WIDTH_M`), the object's cloud comes within :data:`NEAR_TCP_M` of the TCP, and --
  when the cloud before the pick is known -- its lowest point rose with the lift (at least
  :data:`MIN_RISE_FRAC` of it);
* **released** (after a place / insert / hang): the object's cloud is at least :data:`RELEASED_M` from
  the TCP (the retreat left it behind);
* **in** the target (:class:`RelationKind.INSIDE`): released, and the object's base -- its points within
  :data:`BASE_BAND_M` of its lowest point -- lies in the target cloud's bounds (x, y within
  :data:`FOOTPRINT_MARGIN_M`, height between the target's lowest point and its top + :data:`ABOVE_TOP_M`);
* **on** the target (:class:`RelationKind.SUPPORTED`: placed on, hung on, stacked in): released, the
  object's cloud within :data:`CONTACT_M` of the target's, and it does not lie on the table (its lowest
  point at least :data:`OFF_FLOOR_M` above the lowest point of every observed cloud).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError

__all__ = [
    "ABOVE_TOP_M",
    "BASE_BAND_M",
    "CONTACT_M",
    "EMPTY_GRIPPER_WIDTH_M",
    "FOOTPRINT_MARGIN_M",
    "MIN_RISE_FRAC",
    "NEAR_TCP_M",
    "OFF_FLOOR_M",
    "RELEASED_M",
    "EffectCheck",
    "RelationKind",
    "check_held",
    "check_relation",
    "floor_height",
    "relation_kind",
]

EMPTY_GRIPPER_WIDTH_M = 0.004  # fingers closed on nothing read below this (the Panda: ~0 m)
NEAR_TCP_M = 0.03  # a held object's visible points come this close to the TCP
MIN_RISE_FRAC = 0.5  # a held object rises with the lift by at least this fraction of it
RELEASED_M = 0.03  # a released object is at least this far from the TCP after the retreat
BASE_BAND_M = 0.02  # an object's base: its points within this height of its lowest point
FOOTPRINT_MARGIN_M = 0.01  # slack around the target's x, y bounds
ABOVE_TOP_M = 0.02  # an object's base may sit this far above the target's top (a lip, occlusion)
CONTACT_M = 0.02  # a supported object's cloud comes this close to its support's cloud
OFF_FLOOR_M = 0.01  # a supported object's lowest point is this far above the table
# ... or, nested in its support (a bowl in a bowl sits one wall above the table), its base lies over the
# support's footprint at least this far above the table (the support's own bottom is seldom seen: its
# walls hide it).
ABOVE_SUPPORT_M = 0.003


class RelationKind(enum.Enum):
    """How an object-object relation is seen: the object's base inside the target's bounds (``in``), or
    the object resting on / hanging from the target off the table (``on``, ``stacked``, anything else)."""

    INSIDE = "inside"
    SUPPORTED = "supported"


def relation_kind(predicate: str) -> RelationKind:
    """``in`` -> INSIDE; every other relation predicate (``on``, ``stacked``, ...) -> SUPPORTED."""
    return RelationKind.INSIDE if predicate == "in" else RelationKind.SUPPORTED


@dataclass(frozen=True)
class EffectCheck:
    """Whether a skill's effect is seen: ``seen``, the ``effect`` checked (``holding mug_0``,
    ``in mug_1 bin``), the numbers it was judged by (``evidence``: metres, booleans) and, when not
    seen, ``reason`` (what was missing)."""

    effect: str
    seen: bool
    evidence: Mapping[str, Any] = field(default_factory=dict)
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"effect": self.effect, "seen": self.seen, "evidence": dict(self.evidence), "reason": self.reason}


def _points(name: str, cloud: Any) -> np.ndarray:
    """(N, 3) float64 points of a ``PointCloud`` or an array; at least one point."""
    pts = np.asarray(getattr(cloud, "points", cloud), dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InvalidInputError(name, f"points of shape {pts.shape}", "a non-empty (N, 3) point cloud")
    return pts


def _tcp(T_world_ee: Any) -> np.ndarray:
    T = np.asarray(T_world_ee, dtype=float)
    if T.shape != (4, 4):
        raise InvalidInputError("T_world_ee", f"array of shape {T.shape}", "a (4, 4) TCP pose")
    return T[:3, 3]


def _nearest(a: np.ndarray, b: np.ndarray, chunk: int = 512) -> float:
    """Smallest distance between a point of ``a`` (N, 3) and one of ``b`` (M, 3), metres."""
    best = np.inf
    for i in range(0, len(a), chunk):
        d2 = ((a[i : i + chunk, None, :] - b[None, :, :]) ** 2).sum(-1)
        best = min(best, float(d2.min()))
    return float(np.sqrt(best))


def floor_height(clouds: Mapping[str, Any]) -> float:
    """The table height as the clouds show it: the lowest point of every observed cloud (metres). Every
    scene has some object standing on the table whose sides are seen down to it."""
    if not clouds:
        raise InvalidInputError("clouds", "no clouds", "at least one observed object cloud")
    return min(float(_points(f"clouds[{n!r}]", c)[:, 2].min()) for n, c in clouds.items())


def check_held(
    name: str,
    cloud: Any | None,
    T_world_ee: Any,
    gripper_width: float,
    *,
    cloud_before: Any | None = None,
    lift_m: float | None = None,
) -> EffectCheck:
    """Is object ``name`` in the gripper? ``cloud``: its cloud now (None: no camera sees it);
    ``T_world_ee`` (4, 4) and ``gripper_width`` (m): the robot's state now; ``cloud_before``: its cloud
    before the pick and ``lift_m`` the pick's lift (both given: the object must have risen with it)."""
    effect = f"holding {name}"
    ev: dict[str, Any] = {"gripper_width_m": round(float(gripper_width), 4)}
    if cloud is None:
        return EffectCheck(effect, False, ev, f"{name} is not visible")
    pts = _points(f"cloud of {name}", cloud)
    d_tcp = float(np.linalg.norm(pts - _tcp(T_world_ee), axis=1).min())
    ev["tcp_distance_m"] = round(d_tcp, 4)
    missing = []
    if gripper_width < EMPTY_GRIPPER_WIDTH_M:
        missing.append(f"the fingers closed on nothing (width {gripper_width * 1000:.1f} mm)")
    if d_tcp > NEAR_TCP_M:
        missing.append(f"its cloud is {d_tcp * 100:.1f} cm from the TCP (> {NEAR_TCP_M * 100:.0f} cm)")
    if cloud_before is not None and lift_m is not None:
        rise = float(pts[:, 2].min() - _points(f"cloud of {name} before", cloud_before)[:, 2].min())
        ev["rise_m"] = round(rise, 4)
        if rise < MIN_RISE_FRAC * lift_m:
            missing.append(f"it rose {rise * 100:.1f} cm with a {lift_m * 100:.0f} cm lift")
    return EffectCheck(effect, not missing, ev, "; ".join(missing))


def check_relation(
    predicate: str,
    name: str,
    target: str,
    clouds: Mapping[str, Any],
    T_world_ee: Any,
    *,
    floor_z: float | None = None,
) -> EffectCheck:
    """Is ``(predicate name target)`` seen, with the hand let go of ``name``? ``clouds``: name -> the
    clouds observed now (an object missing: not visible); ``T_world_ee`` (4, 4): the TCP now;
    ``floor_z``: the table height (default :func:`floor_height` of ``clouds``; pass the one seen before
    anything was lifted, when every object still stood on the table)."""
    kind = relation_kind(predicate)
    effect = f"{predicate} {name} {target}"
    ev: dict[str, Any] = {"kind": kind.value}
    if target in clouds and name not in clouds:
        # Let go and out of sight with its target in view: most likely hidden in or behind the target (a
        # mug inside the cabinet). Nothing contradicts the effect; replanning on it would act blind.
        ev["unverified"] = True
        return EffectCheck(effect, True, ev, f"{name} not visible (taken as placed: nothing contradicts it)")
    if name not in clouds or target not in clouds:
        gone = [n for n in (name, target) if n not in clouds]
        return EffectCheck(effect, False, ev, f"{', '.join(gone)} not visible")
    obj = _points(f"cloud of {name}", clouds[name])
    tgt = _points(f"cloud of {target}", clouds[target])
    missing = []
    d_tcp = float(np.linalg.norm(obj - _tcp(T_world_ee), axis=1).min())
    ev["tcp_distance_m"] = round(d_tcp, 4)
    if d_tcp < RELEASED_M:
        missing.append(f"{name} is still at the hand ({d_tcp * 100:.1f} cm from the TCP)")
    if kind is RelationKind.INSIDE:
        z0 = obj[:, 2].min()
        base = obj[obj[:, 2] <= z0 + BASE_BAND_M]
        bx, by = base[:, :2].mean(axis=0)
        lo, hi = tgt.min(axis=0), tgt.max(axis=0)
        in_xy = bool(
            lo[0] - FOOTPRINT_MARGIN_M <= bx <= hi[0] + FOOTPRINT_MARGIN_M
            and lo[1] - FOOTPRINT_MARGIN_M <= by <= hi[1] + FOOTPRINT_MARGIN_M
        )
        in_z = bool(lo[2] - FOOTPRINT_MARGIN_M <= z0 <= hi[2] + ABOVE_TOP_M)
        ev.update(
            base_xy=[round(float(bx), 4), round(float(by), 4)],
            base_z=round(float(z0), 4),
            target_lo=np.round(lo, 4).tolist(),
            target_hi=np.round(hi, 4).tolist(),
        )
        if not in_xy:
            missing.append(f"the base of {name} is outside the footprint of {target}")
        if not in_z:
            missing.append(f"the base of {name} is not between the bottom and the top of {target}")
    else:
        contact = _nearest(obj, tgt)
        z0 = float(obj[:, 2].min())
        lift = z0 - (floor_height(clouds) if floor_z is None else floor_z)
        bx, by = obj[obj[:, 2] <= z0 + BASE_BAND_M][:, :2].mean(axis=0)
        lo, hi = tgt.min(axis=0), tgt.max(axis=0)
        nested = bool(
            lo[0] - FOOTPRINT_MARGIN_M <= bx <= hi[0] + FOOTPRINT_MARGIN_M
            and lo[1] - FOOTPRINT_MARGIN_M <= by <= hi[1] + FOOTPRINT_MARGIN_M
            and lift >= ABOVE_SUPPORT_M
        )
        ev.update(contact_m=round(contact, 4), above_table_m=round(lift, 4), nested_in_target=nested)
        if contact > CONTACT_M:
            missing.append(f"{name} is {contact * 100:.1f} cm from {target} (> {CONTACT_M * 100:.0f} cm)")
        if lift < OFF_FLOOR_M and not nested:
            missing.append(f"{name} lies on the table")
    return EffectCheck(effect, not missing, ev, "; ".join(missing))
