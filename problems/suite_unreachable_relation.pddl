; An unreachable goal: mug_1 ON the bin. The domain has no skill that puts a mug on anything (its
; demos put mugs in bins and cabinets), so no skeleton exists; the planner must say which atom fails.
(define (problem suite_unreachable_relation)
  (:domain tabletop)
  (:objects mug_0 mug_1 - mug cabinet - cabinet bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet) (on mug_1 bin))))
