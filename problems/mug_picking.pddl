; MugPicking: pick up a mug of unseen shape (by any grasp) and hold it above the table.
(define (problem mug_picking)
  (:domain tabletop)
  (:objects mug - mug)
  (:init (handempty))
  (:goal (exists (?g - mug-grasp) (holding mug ?g))))
