; The first ToolHang stage: insert the frame into the stand (the noise sweep runs this one).
(define (problem tool_hang_stage1)
  (:domain tabletop)
  (:objects
    stand - stand
    frame - frame
    tool - tool)
  (:init (handempty))
  (:goal (in frame stand)))
