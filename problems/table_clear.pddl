; TableClear: put two mugs of unseen shapes into two bins.
(define (problem table_clear)
  (:domain tabletop)
  (:objects
    mug_0 mug_1 - mug
    bin_0 bin_1 - bin)
  (:init (handempty))
  (:goal (and (in mug_0 bin_0) (in mug_1 bin_1))))
