; MugInsertion: stow a mug of unseen shape into the tight cabinet made for it.
(define (problem mug_insertion)
  (:domain tabletop)
  (:objects
    mug - mug
    cabinet - cabinet)
  (:init (handempty))
  (:goal (in mug cabinet)))
