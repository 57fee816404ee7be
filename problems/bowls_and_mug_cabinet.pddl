; Stack two held-out bowls and push a mug into the cabinet by its handle: the bowl_stack demo's new
; skill beside the mug_handle_cabinet demo's pick and insert. No demo shows the two together.
(define (problem bowls_and_mug_cabinet)
  (:domain tabletop)
  (:objects
    bowl_0 bowl_1 - bowl
    mug - mug
    cabinet - cabinet)
  (:init (handempty))
  (:goal (and (stacked bowl_0 bowl_1) (in mug cabinet))))
