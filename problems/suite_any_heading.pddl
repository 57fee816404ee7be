; TableClearHard with both mugs at any heading (yaw 0-360 deg): the handle may face away from the robot.
(define (problem suite_any_heading)
  (:domain tabletop)
  (:objects mug_0 mug_1 - mug cabinet - cabinet bin - bin)
  (:init (handempty))
  (:goal (and (in mug_0 cabinet) (in mug_1 bin))))
