; An unreachable goal: the bin stands about 0.89 m from the Panda's base, beyond its reach. The
; symbolic plan exists; the drop over the bin has no motion.
(define (problem suite_unreachable_far_bin)
  (:domain tabletop)
  (:objects mug - mug bin - bin)
  (:init (handempty))
  (:goal (in mug bin)))
