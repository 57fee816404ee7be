; A mug (blocker) stands in front of the cabinet opening, on mug_0's way in. The goal also sends the
; blocker to the bin, listed second: the order that moves it out of the way first is the planner's to
; find. (A blocker the goal does not mention cannot be expressed: no predicate of the domain says a
; path is clear, so the planner would never plan to move it.)
(define (problem suite_blocked_opening)
  (:domain tabletop)
  (:objects mug_0 blocker - mug cabinet - cabinet bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet) (in blocker bin))))
