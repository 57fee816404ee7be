; three_mugs mirrored: the cabinet and bin_0 on the robot's right, bin_1 on its left.
(define (problem suite_three_mugs_mirrored)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 mug_2 - mug
    bin_0 bin_1 - bin
    cabinet - cabinet)
  (:init (handempty))
  (:goal (and (in mug_0 bin_0) (in mug_1 bin_1) (in mug_2 cabinet))))
