"""Corrections outside the paper: the settings record of every adaptation step Algorithm 1 does not have,
and the record of which of them fired.

Algorithm 1 (:mod:`nodtamp.skills.adaptation`) solves each pose of a skill by ndf-optimize on the observed
clouds. The shipped descriptor fields are small and blurry: they place a grasp or a query frame to about
a centimetre, and some of their answers are far off. The corrections use the sharp observed points where
the field is vague. Each is one flag of the frozen record :class:`Corrections`, whose other fields are
the corrections' constants; :meth:`Corrections.off` is the paper's method alone (``ours-paper``).

Every adaptation step records, for each enabled correction, whether it fired and whether its result was
taken (:class:`CorrectionUse`, gathered by a :class:`CorrectionLog`; ``AdaptedSkill.corrections_used``).

Where the steps are: the grasp corrections in :mod:`nodtamp.skills.grasp_correction`, the placement
corrections in :mod:`nodtamp.skills.placement_correction`, the local registration of demo points onto
observed ones that both use in :mod:`nodtamp.skills.local_registration`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from nodtamp.errors import InvalidInputError

__all__ = ["Correction", "CorrectionLog", "CorrectionUse", "Corrections"]


class Correction(str, enum.Enum):
    """The corrections outside the paper, in the order they run; each value is its flag in :class:`Corrections`.

    What "fired" (the correction ran, or its trigger held) and "taken" (its result replaced or changed the
    answer) mean for each:

    * ``UPRIGHT_PRIOR``: fired and taken on every skill (the pose search is ``xyz_yaw``).
    * ``RIGID_APPROACH``: fired and taken on every pick (its poses are the demo's moved onto the grasp).
    * ``CONTACT_SHIFT``: fired on every pick; taken when the grasp kept was shifted.
    * ``GRASP_CHECK``: fired when the field's grasp mismatches the demo's (the registration is searched);
      taken when the registered grasp wins.
    * ``LOCAL_REFINEMENT``: fired when the held part or the touched target part is registered; taken when
      either registration corrected the pose.
    * ``HELD_REGISTRATION``: fired when the held frame's local correction was refused and the field failed
      on it; taken when the whole-object registration placed it.
    * ``TARGET_HEADING``: fired on a key pose the field found where the objects touch over many points;
      taken when the heading was changed.
    * ``TARGET_REGISTRATION``: fired on a key pose the field failed on where the objects touch over many
      points; taken when the whole-target registration replaced it.
    * ``SUPPORT_CORRECTION``: fired where the objects touch in few points; taken when the height moved.
    * ``NEXT_MINIMUM``: fired and taken on a skill adapted from a minimum other than ndf-optimize's best
      (the planner found the arm could not carry out the best one).
    * ``TURN_LOOKAHEAD``: fired on a placement a later skill works on (a tool hung on the frame just put
      into its stand) when that later skill is out of reach as planned; taken when the placement was
      turned about its symmetry axis.
    * ``IN_HAND_REGISTRATION`` (closed-loop execution only): fired after every pick whose object is seen in
      the hand before a tight placement; taken when the object sits farther from where the plan holds it
      than the tolerance and the placement's set-points were moved.
    * ``PLACED_TARGET_REGISTRATION`` (closed-loop execution only): fired before every tight placement onto
      an object the run itself placed earlier and sees now; taken where that object sits farther from where
      the plan left it than the tolerance and the placement was adapted again or its set-points moved.
    """

    UPRIGHT_PRIOR = "upright_prior"
    RIGID_APPROACH = "rigid_approach"
    CONTACT_SHIFT = "contact_shift"
    GRASP_CHECK = "grasp_check"
    LOCAL_REFINEMENT = "local_refinement"
    HELD_REGISTRATION = "held_registration"
    TARGET_HEADING = "target_heading"
    TARGET_REGISTRATION = "target_registration"
    SUPPORT_CORRECTION = "support_correction"
    NEXT_MINIMUM = "next_minimum"
    TURN_LOOKAHEAD = "turn_lookahead"
    IN_HAND_REGISTRATION = "in_hand_registration"
    PLACED_TARGET_REGISTRATION = "placed_target_registration"

    def __str__(self) -> str:
        return str(self.value)


@dataclass(frozen=True)
class CorrectionUse:
    """One correction in one adaptation step: ``fired`` (it ran / its trigger held), ``taken`` (its result
    changed the answer), ``detail``: figures of what it measured or did (name -> float, SI units as named)."""

    name: Correction
    fired: bool
    taken: bool
    detail: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Corrections:
    """The adaptation steps outside the paper: one flag each, and their constants (all on by default).

    Flags (what / why / when; more in ``docs/adaptation.md``):

    * ``upright_prior``: the pose search is ``T = [R_z(theta) | t] @ T_demo`` (``dof="xyz_yaw"``: the demo
      pose shifted by the difference of the observed and demo cloud centroids, turned about the vertical
      through the observed cloud's mean), for the hand-object key pose, the object-object query-frame
      trajectory and the z_q placement of the query frame on the held object; off, the paper's full SE(3)
      search (``dof="se3"``). Objects rest upright on a known, level table, so a demo pose's orientation
      relative to gravity carries over and shape variation mostly changes where it is and its heading; the
      full search finds upside-down twins of symmetric shapes. Every skill.
    * ``rigid_approach``: the poses of a pick before the grasp are the demo's moved rigidly onto the adapted
      grasp. Refined one by one, the poses high above the object, where the field says little, drifted tens
      of degrees in heading and swept the open hand through the object. Every pick.
    * ``contact_shift``: the adapted grasp is moved along its closing and approach axes until the observed
      points between its pads sit where the demo's did (:func:`~nodtamp.skills.grasp_correction.contact_shift`):
      the field places grasps a centimetre or two off the wall they should straddle, the points are sharp.
      Every pick whose demo and adapted grasps hold ``contact_min_points`` between the pads.
    * ``grasp_check``: unless the observed points between the adapted grasp's pads lie as the demo object's
      lay between the demo's (``grasp_mismatch`` within ``grasp_mismatch_ok_m``), the demo grasp registered
      by the part it holds (``grasp_registration``) is a second candidate, taken where it matches the
      demo's contact better by more than ``grasp_take_margin_m`` (a near-tie keeps the field's). The
      blurry field puts some grasps beside the object, a handle grasp 2-4 cm off the handle, or a rim grasp
      a quarter turn round the rim where the fingers slide along the wall instead of closing across it.
      Every pick whose field grasp mismatches.
    * ``local_refinement``: where the two objects meet, the demo's own points are registered onto the
      observed ones (``local_correction``): the held object's part near the target (its query frame, from
      ``held_turns_deg`` headings) and the target's points where they touch (translation only); the query
      trajectory is then the demo's moved rigidly onto the corrected key pose. The field places a query
      frame to about a centimetre, a peg's clearance in its hole is 5 mm. Object-object skills: the held side
      when its meeting region is at most ``held_part_max`` of its cloud, the target side where the objects
      touch over at least ``touch_min_points`` demo points.
    * ``held_registration``: a query frame on the held object the field failed on (descriptor distance above
      ``field_fail_loss``) and the local correction could not reach is placed by registering the demo's whole
      held object onto the observed one (``target_registration``). Object-object skills, held side.
    * ``target_heading``: where the objects touch over many points (a peg in its hole, a ring on a hook), the
      key pose first takes the heading the whole demo target registers best at (``target_heading``): a round
      hole fixes none. Object-object skills whose key pose the field found.
    * ``target_registration``: a key pose the field failed on (descriptor distance above ``field_fail_loss``)
      is replaced by the demo relation on the registered target (``target_registration``). Object-object
      skills touching over many points.
    * ``support_correction``: where the objects touch in few points (a mug set on a cabinet's floor), the held
      object ends as high above the target's surface under it as the demo's did (``support_correction``).
    * ``next_minimum``: when the arm cannot carry out an adapted skill (no IK for its key pose, its set-points
      out of reach or sweeping the arm into another object, no motion to it), the planner adapts it again
      from the next distinct minimum of ndf-optimize's random starts, up to ``next_minimum_tries`` times
      (a stream's next sample, as in PDDLStream; Algorithm 1 takes the best minimum only). A blurry field's
      best minimum of a grasp is often its upside-down or turned twin, which the table or the wrist's range
      rules out. Every skill whose best minimum the arm cannot carry out.
    * ``turn_lookahead``: a placement that a later skill works on (a frame put into its stand, then a tool
      hung on it) is looked ahead: the later skill is adapted once on the belief after the placement, and
      where the arm cannot carry it out, the placement is turned about the inserted part's vertical axis (the
      middle of the widest run of 15 deg turns that bring it into reach) -- only where the target's cloud
      around that axis maps onto itself under the turn (a peg in a round hole stands at any heading; the demo's
      heading relative to the stand is one of many). Algorithm 1 adapts each skill alone, and the demo's
      heading can leave the later skill beyond the wrist's range. Placements a later skill works on.
    * ``in_hand_registration``: in closed-loop execution (``execute(replan=N)``, N > 0), after a pick whose
      object the next step sets down in a tight placement (the demo's objects touching over
      ``touch_min_points``), the object's cloud seen before the pick, carried by the hand, is registered
      onto the cloud seen in the hand (:func:`~nodtamp.perception.in_hand.register_in_hand`); where it sits
      more than ``in_hand_tolerance_m`` from where the plan holds it, the placement's set-points are moved
      so the object follows the planned path (no replan is spent). Closing fingers push a part a grasp
      straddles off-centre into the middle; the plan carries it rigidly from the grasp, and a few
      millimetres decide an insertion; a mug set into a cabinet tolerates a centimetre. Algorithm 1 runs
      open loop. Picks before a tight placement, in closed-loop execution.
    * ``placed_target_registration``: in closed-loop execution, before a tight placement onto an object an
      earlier skill of the run set down (a tool hung on the frame just put into its stand), the cloud the
      plan believed for that object (the observed one, moved as the plan moved it) is registered onto the
      one seen now, on the parts both views hold (:func:`~nodtamp.perception.belief_fit.register_belief`);
      where it sits more than ``placed_target_tolerance_m`` from where the plan left it, the rest of the plan
      is adapted again to the target as seen (a replan from the observed state that spends none of the
      budget, once per target), or where that finds no plan, the placement's set-points are moved with it
      (world frame). A part let go in a hole settles tilted within its clearance, and a few degrees at a
      stand's base are centimetres at the frame's arm; the plan adapted the placement to where it meant the
      part to stand, and to the cloud seen before it was moved, from another side than the demo's.
      Tight placements onto placed objects, in closed loop.

    The constants are in SI units as their names say (``_m`` metres, ``_deg`` degrees).
    """

    upright_prior: bool = True
    rigid_approach: bool = True
    contact_shift: bool = True
    grasp_check: bool = True
    local_refinement: bool = True
    held_registration: bool = True
    target_heading: bool = True
    target_registration: bool = True
    support_correction: bool = True
    next_minimum: bool = True
    turn_lookahead: bool = True
    in_hand_registration: bool = True
    placed_target_registration: bool = True

    # The region between the Panda's finger pads in the TCP frame: pad half-width (x), half the maximum
    # opening (y, the closing axis), pad half-length (z, the approach axis).
    finger_box_m: tuple[float, float, float] = (0.012, 0.04, 0.012)
    # grasp_mismatch's truncation: the mismatch of a grasp of nothing is twice it.
    grasp_mismatch_tau_m: float = 0.005
    # A grasp that matches the demo's at least this well (grasp_mismatch) is not checked against the
    # registration's: measured on held-out mugs, good field grasps 2.3-2.9 mm, the registration's 2.2-3.7 mm.
    grasp_mismatch_ok_m: float = 0.0025
    # The registration's grasp is taken only where it matches the demo's contact better by more than this,
    # unless the plan next sets the object down in a tight placement (adapt_skill's next_skill): a near-tie
    # says both grasps hold the part as the demo did, and a loose placement tolerates the difference, so
    # the field's (the paper's) stands. Development seeds 200-219, ours: the grasp check's grasp taken on
    # 50 -> 15 % of MugPicking picks, 70 -> 10 % MugInsertion, 42 -> 10 % TableClear, 52 -> 26 %
    # TableClearHard, successes about the same (20, 19, 20 -> 19, 14 -> 15 of 20); applied before ToolHang's
    # tight placements too, hangs fell 13 -> 9 of 20.
    grasp_take_margin_m: float = 0.001
    # Points between the finger pads that make a grasp of something.
    contact_min_points: int = 8

    # The grasp registration's coarse search (grasp_registration): headings about the vertical through the
    # observed cloud's mean, and shifts of the aligned means (heights differ most between instances, a handle
    # sits higher on a taller mug); then the demo points within grasp_region_m of the demo TCP are
    # registered locally. Measured against ground truth: on the 9 held-out MugPicking mugs' handle picks
    # 1.0-7.5 mm and 1.8-6.6 deg (the best coarse grasp alone 1.4-9.1 mm, 4-23 deg; a 3 cm region 0.9-8.9 mm);
    # the whole-mug registration (target_registration) put 2 of 9 (the field's failures there) 86-108 mm off
    # -- a mug's body fixes no heading, its starts' costs within 1 %. On ToolHang's tool (10 scenes) 2-3.5 mm
    # across the bar and 1.0-1.7 deg, 1.8-10.6 mm along it (a 3 cm region: up to 18 mm; the whole-tool
    # registration 2-12 mm), in 0.5-1.6 s (the whole registration 7-12 s).
    grasp_search_turns_deg: tuple[float, ...] = tuple(range(0, 360, 10))
    grasp_search_dz_m: tuple[float, ...] = (-0.02, -0.01, 0.0, 0.01, 0.02)
    grasp_search_dxy_m: tuple[float, ...] = (-0.015, 0.0, 0.015)
    grasp_region_m: float = 0.05
    # Coarse candidates within this fraction of the lowest mismatch tie: a rim scores alike all round (the
    # demo's heading measured 2-5 % above the lowest on TableClear rims), the next handle heading 11 % above.
    grasp_tie_ratio: float = 0.1

    # Where two objects meet: the held object's points within local_radius_m of the target at release, and
    # the target's points within touch_radius_m of the held object there, are the regions the placement is
    # registered on; the balls compared reach local_margin_m beyond a region so a part's end that lies a
    # little farther out is still in view. Measured on ToolHang stage 1, 12 scenes (peg tip in the query
    # frame / hole in the key pose's frame against the ground truth): the held peg's tip to a median 1.5 mm
    # with 5 cm (10 mm with 1 cm); the stand's hole laterally to a median 0.3 mm, max 1.5, with 1 cm -- with
    # 5 cm the post's sides, seen from one side and of another width than the demo's, pull it a median 8 mm off.
    local_radius_m: float = 0.05
    touch_radius_m: float = 0.01
    local_margin_m: float = 0.03
    # Corrections beyond these are not refinements but a different answer; ndf-optimize's pose stands then.
    max_local_shift_m: float = 0.05
    max_local_turn_deg: float = 45.0
    # Registration passes at most (a pass that moves the region less than 0.5 mm ends them).
    local_passes: int = 3
    # The target is registered only where the objects touch over at least this many demo points: a mug set
    # into a cabinet or a bin touches it in a few points (7 and 15 of 2000), and the ball around those, mostly
    # walls of another instance's size, moved it off (measured on MugInsertion: 4 of 20 scenes lost); a peg's
    # rim (54) and a hook (120) are what the placement is about.
    touch_min_points: int = 20
    # The held object's meeting region is registered only when it is at most this fraction of its cloud:
    # where the whole held object meets the target (a mug inside a cabinet), registering the demo's whole
    # object onto another instance turns it by their difference in shape (measured on MugInsertion: 2 of 4
    # scenes lost).
    held_part_max: float = 0.5
    # A start turned away from ndf-optimize's answer must register this much better (cost ratio) to replace it.
    turn_win_ratio: float = 0.8
    # The turned starts tried for the query frame on the held object (about the vertical).
    held_turns_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    # The target-heading search: headings within heading_span_deg of the field's, every heading_step_deg;
    # registration costs within heading_tie_ratio of the best count as a tie. The whole-cloud costs of
    # another instance's shape differ little between headings (ToolHang stand: 6.8 mm aligned, 7.8 mm at
    # 45 deg off; the noise between neighbouring headings about 0.2 mm), hence the narrow tie. The clouds are
    # subsampled to heading_points for it.
    heading_span_deg: float = 60.0
    heading_step_deg: float = 10.0
    heading_tie_ratio: float = 0.95
    heading_points: int = 600
    # A pose whose descriptor distance (unit-norm features, 0-2) ends above this is taken as the field's
    # failure, and the whole-object registration (target_registration) replaces it. Measured: found key
    # poses 0.10-0.29 (ToolHang insertion, 6 scenes; the hang on a frame observed standing, 2 scenes); the
    # hang on a frame seen lying and moved by the plan 0.95-0.98, its ring 8-10 cm off. On the held object a
    # high distance alone is common where the local correction succeeds (held mugs and tools 0.2-0.9,
    # measured on 20 scenes), hence held_registration also needs that correction refused.
    field_fail_loss: float = 0.6
    # Starts (the best of a coarse yaw x shift search) refined by the whole-object registration.
    fallback_starts: int = 3

    # The support-height correction (support_height): the target's points under the held object (within
    # its footprint's 90th-percentile radius + support_grow_m about its centre, from support_below_m below
    # its lowest point to support_above_m above it), binned by height every support_bin_m; the fullest bin,
    # with at least support_min_points points, is the surface. It applies where the demo set the held object
    # down, at most support_gap_max_m above such a surface, and moves the placement by at most
    # support_max_shift_m. A mug the demo dropped into a bin from 12 mm is no such case: there the height
    # matters little, and raising a mug 11.6 mm to the demo's drop (the field had it 0.5 mm above the
    # floor) left it caught on the fingers. Measured on MugInsertion (4 scenes, against ground truth): the
    # cabinet's inner floor found at 12.0 mm above its base every time (true 12.0) from 50-98 points (the
    # demo's from 112); the field's release heights 2.9-14.9 mm above the stowed pose became 4.1-5.0 mm --
    # the demo's own release 4.6 mm above the floor. A mug's rim clears the cabinet's top slab by 15 mm at
    # the stowed pose, the insertion lifts it 1 cm, so the field's 10-15 mm had the rim catch the slab's
    # front edge (3 of the 4 scenes).
    support_grow_m: float = 0.06
    support_below_m: float = 0.03
    support_above_m: float = 0.01
    support_bin_m: float = 0.002
    support_min_points: int = 10
    support_gap_max_m: float = 0.008
    support_max_shift_m: float = 0.03
    # The held object's bottom: this percentile of its points' heights (robust to a stray low point).
    bottom_percentile: float = 0.5

    # The next minima tried for a skill the arm cannot carry out (each costs one adaptation and one motion
    # query): of solve's 8 starts, 4 are refined to the end, and further ones are coarse.
    next_minimum_tries: int = 3

    # A picked object that sits farther than this (largest displacement of its cloud's points) from where
    # the plan holds it has its placement retargeted (in_hand_registration): half the 5 mm clearance of a
    # peg in its hole, the tightest of the demonstrated placements. Measured on development scenes (a
    # frame lying on the table, 8 picks, python -m nodtamp.bench.in_hand): the frame moved 0.7-4.5 mm in
    # the hand; the two over 3 mm are the two whose insertions met the stand's rim open loop.
    in_hand_tolerance_m: float = 0.0025
    # A placed target that sits farther than this from where the plan left it has the placement onto it
    # moved (placed_target_registration): the same half clearance.
    placed_target_tolerance_m: float = 0.0025

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in _FLAGS:
                if not isinstance(v, bool):
                    raise InvalidInputError(f"Corrections.{f.name}", v, "True or False")
                continue
            # Scalars are sizes, counts and ratios (>= 0); tuples are search grids (shifts may be negative).
            many = isinstance(v, tuple)
            for x in v if many else (v,):
                number = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                if not number or (x < 0 and not many):
                    raise InvalidInputError(f"Corrections.{f.name}", v, "finite numbers" + ("" if many else " >= 0"))

    @classmethod
    def off(cls, **constants: object) -> Corrections:
        """Every correction off: the paper's method alone (``ours-paper``); ``constants`` as in the default."""
        return cls(**{c.value: False for c in Correction}, **constants)

    def enabled(self, correction: Correction) -> bool:
        """Whether ``correction`` is on."""
        return bool(getattr(self, correction.value))

    @property
    def dof(self) -> str:
        """The pose family ndf-optimize searches: ``xyz_yaw`` under the upright prior, else ``se3``."""
        return "xyz_yaw" if self.upright_prior else "se3"


_FLAGS = frozenset(c.value for c in Correction)


class CorrectionLog:
    """What the corrections did in one adaptation step, gathered as the step runs: :meth:`fired` and
    :meth:`taken` (which implies fired) with figures; :meth:`uses` gives the frozen records."""

    def __init__(self, corrections: Corrections) -> None:
        self.corrections = corrections
        self._fired: set[Correction] = set()
        self._taken: set[Correction] = set()
        self._detail: dict[Correction, dict[str, float]] = {}

    def fired(self, name: Correction, **detail: float) -> None:
        """``name`` ran (or its trigger held); ``detail``: figures to record with it."""
        self._fired.add(name)
        self._detail.setdefault(name, {}).update({k: float(v) for k, v in detail.items()})

    def taken(self, name: Correction, **detail: float) -> None:
        """``name``'s result changed the answer (it fired too)."""
        self.fired(name, **detail)
        self._taken.add(name)

    def uses(self) -> tuple[CorrectionUse, ...]:
        """One record per enabled correction (and per disabled one that fired, which would be a bug), in
        :class:`Correction` order."""
        return tuple(
            CorrectionUse(c, c in self._fired, c in self._taken, dict(self._detail.get(c, {})))
            for c in Correction
            if self.corrections.enabled(c) or c in self._fired
        )
