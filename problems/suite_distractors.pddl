; three_mugs with two distractor mugs standing near the paths; the goal does not mention them (they are
; declared so the planner perceives and avoids them).
(define (problem suite_distractors)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 mug_2 distractor_0 distractor_1 - mug
    bin_0 bin_1 - bin
    cabinet - cabinet)
  (:init (handempty))
  (:goal (and (in mug_0 bin_0) (in mug_1 bin_1) (in mug_2 cabinet))))
