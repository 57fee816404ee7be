; A mug into the bin and another into the cabinet from a cluttered table: two more mugs stand around
; as clutter (declared, so the planner knows them; the goal does not mention them).
(define (problem cluttered_bin_cabinet)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 mug_2 mug_3 - mug
    cabinet - cabinet
    bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 bin) (in mug_1 cabinet))))
