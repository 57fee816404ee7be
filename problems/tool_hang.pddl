; ToolHang: insert the frame's peg into the stand, then hang the tool on the frame's hook.
(define (problem tool_hang)
  (:domain tabletop)
  (:objects
    stand - stand
    frame - frame
    tool - tool)
  (:init (handempty))
  (:goal (and (in frame stand) (on tool frame))))
