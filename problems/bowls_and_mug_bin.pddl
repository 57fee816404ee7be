; Stack two held-out bowls and put a mug in the bin: the bowl_stack demo's new skill (stack, relation
; stacked) beside the mug_rim_bin demo's pick and place. No demo shows the two together.
(define (problem bowls_and_mug_bin)
  (:domain tabletop)
  (:objects
    bowl_0 bowl_1 - bowl
    mug - mug
    bin - bin)
  (:init (handempty))
  (:goal (and (stacked bowl_0 bowl_1) (in mug bin))))
