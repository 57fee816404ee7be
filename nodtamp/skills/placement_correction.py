"""The corrections of an object-object skill outside the paper: local refinement, held-object
registration, target heading, target registration, support correction.

Algorithm 1 places the query frame on the held object (z_q) and solves the query-frame trajectory on the
target; :func:`correct_held_frame` and :func:`correct_placement` apply the enabled corrections to those two
answers, on the regions where the demo's objects met (:func:`meeting_regions`); :func:`support_correction`
is the height fix where the objects touch in few points. Which correction does what, why and when:
:class:`~nodtamp.skills.corrections.Corrections`. Points are world-frame ``(N, 3)`` arrays in metres;
poses ``(4, 4)``, trajectories ``(K, 4, 4)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nodtamp.geometry import invert_pose, transform_points
from nodtamp.skills.corrections import Correction, CorrectionLog, Corrections
from nodtamp.skills.local_registration import local_correction, near, target_heading, target_registration, yaw
from nodtamp.skills.modes import OBJECT_OBJECT
from nodtamp.skills.skill import Skill

__all__ = [
    "MeetingRegions",
    "correct_held_frame",
    "correct_placement",
    "key_corrections_on",
    "meeting_regions",
    "support_correction",
    "support_height",
    "tight_placement",
]

# The corrections that work on where the objects meet.
_PLACEMENT = (
    Correction.LOCAL_REFINEMENT,
    Correction.HELD_REGISTRATION,
    Correction.TARGET_HEADING,
    Correction.TARGET_REGISTRATION,
    Correction.SUPPORT_CORRECTION,
)
# The corrections that replace a placement's key pose and then carry the demo's motion rigidly onto it.
_KEY = (Correction.TARGET_REGISTRATION, Correction.TARGET_HEADING, Correction.LOCAL_REFINEMENT)


def key_corrections_on(corrections: Corrections) -> bool:
    """Whether a correction that may replace a placement's key pose (and with it the whole trajectory) is on."""
    return any(corrections.enabled(x) for x in _KEY)


def support_height(
    target_points: np.ndarray, held_points: np.ndarray, *, corrections: Corrections | None = None
) -> tuple[float, float] | None:
    """(surface z, held bottom z) in metres: the horizontal surface of ``target_points`` (N, 3, world)
    under ``held_points`` (M, 3, world, the held object where a placement puts it) and the held object's
    bottom height (``bottom_percentile`` of its heights); None when no surface holds ``support_min_points``
    (see the ``support_*`` fields of :class:`~nodtamp.skills.corrections.Corrections`)."""
    c = corrections or Corrections()
    P = np.asarray(target_points, dtype=float)
    H = np.asarray(held_points, dtype=float)
    bottom = float(np.percentile(H[:, 2], c.bottom_percentile))
    centre = H[:, :2].mean(axis=0)
    radius = float(np.percentile(np.linalg.norm(H[:, :2] - centre, axis=1), 90)) + c.support_grow_m
    z = P[(np.linalg.norm(P[:, :2] - centre, axis=1) < radius)
          & (P[:, 2] > bottom - c.support_below_m) & (P[:, 2] < bottom + c.support_above_m), 2]
    if len(z) < c.support_min_points:
        return None
    # A horizontal surface is a peak of the heights; walls inside the window spread over all of them.
    bins = np.floor((z - z.min()) / c.support_bin_m).astype(int)
    counts = np.bincount(bins)
    peak = int(np.argmax(counts))
    if counts[peak] < c.support_min_points:
        return None
    on = z[np.abs(z - (z.min() + (peak + 0.5) * c.support_bin_m)) <= c.support_bin_m]
    return float(np.median(on)), bottom


def support_correction(
    demo_held: np.ndarray,
    demo_target: np.ndarray,
    T_demo_release: np.ndarray,
    held: np.ndarray,
    target: np.ndarray,
    T_release: np.ndarray,
    *,
    corrections: Corrections | None = None,
) -> float | None:
    """Vertical shift (m) of a placement so the held object ends as high above the target's supporting
    surface as the demo's did: ``T_demo_release`` / ``T_release`` (4, 4) carry the held clouds
    ``demo_held`` / ``held`` (N, 3, world, as observed before the pick) to where the demo let go and where
    the adapted placement lets go; ``demo_target`` / ``target`` (M, 3) are the target clouds.

    For a held object set down inside a container it touches in a few points (a mug on a cabinet's floor),
    where the local registration has nothing to hold on to: the field puts the placement a centimetre or
    more too high or low, and a container's opening leaves less than that (not in the paper; measured
    figures at the ``support_*`` fields of :class:`~nodtamp.skills.corrections.Corrections`). None when the
    demo did not set it down (let go within ``support_gap_max_m`` of a surface), no surface is seen under
    the adapted placement, or the shift would exceed ``support_max_shift_m``."""
    c = corrections or Corrections()
    demo = support_height(demo_target, transform_points(T_demo_release, demo_held), corrections=c)
    if demo is None:
        return None
    gap = demo[1] - demo[0]
    if not -c.support_bin_m <= gap <= c.support_gap_max_m:
        return None
    new = support_height(target, transform_points(T_release, held), corrections=c)
    if new is None:
        return None
    dz = new[0] + gap - new[1]
    return dz if abs(dz) <= c.support_max_shift_m else None


@dataclass(frozen=True, eq=False)
class MeetingRegions:
    """Where a demo's held object and target met when it let go.

    Fields:
        T_release: (4, 4) carries the demo's held cloud, as observed before the pick, to where it was let go
            (``T_world_query[-1] @ inv(T_world_query0)`` of the demo).
        held: (R, 3) the held object's demo points within ``local_radius_m`` of the target at release, in
            the held object's place before the pick.
        target: (S, 3) the target's demo points within ``touch_radius_m`` of the held object at release.
    """

    T_release: np.ndarray
    held: np.ndarray
    target: np.ndarray


def tight_placement(skill: Skill, corrections: Corrections) -> bool:
    """``skill`` sets its held object down where the two touch over at least ``touch_min_points`` demo
    points (a peg in its hole, a ring on a hook), as the placement corrections judge it: a mug set into a
    cabinet or a bin touches it in a few points and tolerates centimetres in the hand. False for a pick."""
    if skill.mode != OBJECT_OBJECT:
        return False
    meeting = meeting_regions(skill, dataclasses.replace(corrections, local_refinement=True))
    return meeting is not None and len(meeting.target) >= corrections.touch_min_points


def meeting_regions(skill: Skill, corrections: Corrections) -> MeetingRegions | None:
    """The meeting regions of an object-object ``skill``'s demo; None when no correction that uses them is on."""
    c = corrections
    if not any(c.enabled(x) for x in _PLACEMENT):
        return None
    demo_h = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
    demo_t = np.asarray(skill.clouds[skill.params[1]].points, dtype=float)
    # The demo's meeting regions: its held points near the target at release, the target's touching them.
    release = skill.T_world_query[-1] @ invert_pose(skill.T_world_query0)
    held_release = demo_h @ release[:3, :3].T + release[:3, 3]
    near_h = near(held_release, demo_t, c.local_radius_m)
    near_t = near(demo_t, held_release, c.touch_radius_m)
    near_h = (near_h - release[:3, 3]) @ release[:3, :3]  # back to the held object on the demo table
    return MeetingRegions(release, near_h, near_t)


def _moved_m(C: np.ndarray, T: np.ndarray) -> float:
    """How far the world correction ``C`` moves the origin of pose ``T`` (metres)."""
    return float(np.linalg.norm((C @ T)[:3, 3] - T[:3, 3]))


def correct_held_frame(
    skill: Skill,
    meeting: MeetingRegions | None,
    T_world_q0: np.ndarray,
    held_points: np.ndarray,
    query_loss: float,
    corrections: Corrections,
    log: CorrectionLog,
    meta: dict,
) -> np.ndarray:
    """The query frame on the held object (4, 4), as z_q placed it on the observed ``held_points`` (M, 3) at
    descriptor distance ``query_loss``, with local refinement and held-object registration applied where on.
    Writes ``held_registration`` / ``held_correction`` (4, 4) to ``meta``; ``log`` records what fired."""
    c = corrections
    if meeting is None or not (c.local_refinement or c.held_registration):
        return T_world_q0
    demo_h = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
    # Only a part is registered locally: where the whole held object meets the target (a mug inside a
    # cabinet), registering the demo's whole object onto another instance turns it by their difference in
    # shape -- rigid registration of different shapes, which the field is there to avoid.
    if not 0 < len(meeting.held) <= c.held_part_max * len(demo_h):
        return T_world_q0

    def refined(T_world_q0: np.ndarray) -> np.ndarray | None:
        log.fired(Correction.LOCAL_REFINEMENT)
        return local_correction(
            demo_h, meeting.held, skill.T_world_query0, T_world_q0, held_points, c.dof, c.held_turns_deg,
            corrections=c,
        )

    C = refined(T_world_q0) if c.local_refinement else None
    if C is None and c.held_registration and float(query_loss) > c.field_fail_loss:
        # The field did not find the query frame on the held object, and its answer is beyond the local
        # correction's reach (measured on ToolHang: descriptor distance 0.89, the frame planned 70 mm off in
        # its stand): the demo's whole held object registered onto the observed one places it instead,
        # refined where the objects meet.
        log.fired(Correction.HELD_REGISTRATION, query_loss=float(query_loss))
        T_reg = target_registration(demo_h, skill.T_world_query0, held_points, corrections=c)
        if T_reg is not None:
            log.taken(Correction.HELD_REGISTRATION, moved_m=float(np.linalg.norm(T_reg[:3, 3] - T_world_q0[:3, 3])))
            T_world_q0 = T_reg
            meta["held_registration"] = T_reg
            C = refined(T_world_q0) if c.local_refinement else None
    if C is not None:
        log.taken(Correction.LOCAL_REFINEMENT, held_moved_m=_moved_m(C, T_world_q0))
        T_world_q0 = C @ T_world_q0
        meta["held_correction"] = C
    return T_world_q0


def correct_placement(
    skill: Skill,
    meeting: MeetingRegions | None,
    T_world_query: np.ndarray,
    losses: np.ndarray,
    T_world_q0: np.ndarray,
    held_points: np.ndarray,
    target_points: np.ndarray,
    corrections: Corrections,
    log: CorrectionLog,
    meta: dict,
    whole: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The query-frame trajectory (K, 4, 4) Algorithm 1 solved on the observed ``target_points`` (M, 3)
    (descriptor distances ``losses`` (K,)), with target registration or target heading, local refinement
    and support correction applied where on, and its losses; ``T_world_q0`` (4, 4): the query frame on the
    observed ``held_points``. ``whole``: where ``T_world_query`` has only its key pose (the last) refined,
    the fully refined trajectory and its losses, asked for only where no correction replaced the key pose.
    Writes ``target_registration`` / ``target_heading`` / ``target_correction`` (4, 4) and
    ``support_shift_m`` to ``meta``; ``log`` records what fired."""
    c = corrections

    def field_answer() -> tuple[np.ndarray, np.ndarray]:
        return (T_world_query, losses) if whole is None else whole()

    if meeting is None:
        return field_answer()
    demo_t = np.asarray(skill.clouds[skill.params[1]].points, dtype=float)
    if len(meeting.target) >= c.touch_min_points:
        T_demo_key = skill.T_world_query[-1]
        T_key = T_world_query[-1]
        H = C = None
        registered = False
        if c.target_registration and float(losses[-1]) > c.field_fail_loss:
            # The field did not find the demo's feature on this target: take the key pose from the whole
            # target's registration and refine that instead.
            log.fired(Correction.TARGET_REGISTRATION, key_loss=float(losses[-1]))
            T_reg = target_registration(demo_t, T_demo_key, target_points, corrections=c)
            if T_reg is not None:
                log.taken(Correction.TARGET_REGISTRATION, moved_m=float(np.linalg.norm(T_reg[:3, 3] - T_key[:3, 3])))
                T_key, registered = T_reg, True
                meta["target_registration"] = T_reg
        elif c.target_heading:
            # The heading from the whole target, then the position from where the objects touch,
            # translation only: that is often round (a hole's rim), fixing no heading.
            log.fired(Correction.TARGET_HEADING)
            H = target_heading(demo_t, T_demo_key, T_key, target_points, corrections=c)
            if H is not None:
                log.taken(Correction.TARGET_HEADING, turn_deg=float(np.degrees(yaw(H[:3, :3]))))
                T_key = H @ T_key
                meta["target_heading"] = H
        if c.local_refinement:
            log.fired(Correction.LOCAL_REFINEMENT)
            C = local_correction(demo_t, meeting.target, T_demo_key, T_key, target_points, "xyz", corrections=c)
            if C is not None:
                log.taken(Correction.LOCAL_REFINEMENT, target_moved_m=_moved_m(C, T_key))
                T_key = C @ T_key
                meta["target_correction"] = C
        if H is not None or C is not None or registered:
            # The registered key pose is good to a few mm; the poses before it, each refined on its own,
            # carry the field's noise of the same size, which tilts a short insertion's line by many
            # degrees. The demo's motion moved rigidly onto the key pose keeps the line straight.
            return T_key @ invert_pose(T_demo_key) @ skill.T_world_query, losses
        return field_answer()
    T_world_query, losses = field_answer()
    if c.support_correction:
        # A held object set into a container it touches in few points: only its height above the surface
        # it rests on is corrected.
        log.fired(Correction.SUPPORT_CORRECTION)
        demo_h = np.asarray(skill.clouds[skill.params[0]].points, dtype=float)
        dz = support_correction(
            demo_h, demo_t, meeting.T_release, held_points, target_points,
            T_world_query[-1] @ invert_pose(T_world_q0), corrections=c,
        )
        if dz is not None:
            log.taken(Correction.SUPPORT_CORRECTION, shift_m=dz)
            T_world_query = T_world_query.copy()
            T_world_query[:, 2, 3] += dz
            meta["support_shift_m"] = dz
    return T_world_query, losses
