; Four mugs into two bins and the cabinet: bin_1 receives two (mug_1, then mug_3). No demo shows more
; than one mug, nor a mug dropped into an occupied bin.
(define (problem suite_four_mugs)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 mug_2 mug_3 - mug
    bin_0 bin_1 - bin
    cabinet - cabinet)
  (:init (handempty))
  (:goal (and (in mug_0 bin_0) (in mug_1 bin_1) (in mug_2 cabinet) (in mug_3 bin_1))))
