; three_mugs' scene with the objects and the goal atoms in reverse order: the outcome should not depend
; on the order a user happens to write them in.
(define (problem suite_goal_order)
  (:domain tabletop)
  (:objects
    cabinet - cabinet
    bin_1 bin_0 - bin
    mug_2 mug_1 mug_0 - mug)
  (:init (handempty))
  (:goal (and (in mug_2 cabinet) (in mug_1 bin_1) (in mug_0 bin_0))))
