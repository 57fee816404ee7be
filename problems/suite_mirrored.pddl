; TableClearHard mirrored: the cabinet on the robot's right, the bin on its left (the demos were recorded
; with the cabinet on the left).
(define (problem suite_mirrored)
  (:domain tabletop)
  (:objects mug_0 mug_1 - mug cabinet - cabinet bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet) (in mug_1 bin))))
