; TableClearHard: stow mug_0 into the side-opening cabinet (only a handle grasp fits) and put mug_1
; into the bin.
(define (problem table_clear_hard)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 - mug
    cabinet - cabinet
    bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet) (in mug_1 bin))))
