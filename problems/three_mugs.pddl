; Three mugs: two into two bins (rim grasps) and one into the cabinet (handle grasp). No demo shows
; more than one mug; the skeleton chains six skills from two demos.
(define (problem three_mugs)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 mug_2 - mug
    bin_0 bin_1 - bin
    cabinet - cabinet)
  (:init (handempty))
  (:goal (and (in mug_0 bin_0) (in mug_1 bin_1) (in mug_2 cabinet))))
