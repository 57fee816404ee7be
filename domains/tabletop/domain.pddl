(define (domain tabletop-domain)
 (:requirements :strips :typing :negative-preconditions :disjunctive-preconditions :equality :existential-preconditions)
 (:types
    item grasp - object
    bowl-grasp frame-grasp mug-grasp tool-grasp - grasp
    bowl frame stand mug cabinet bin tool - item
 )
 (:constants
   g_bowl_0 - bowl-grasp
   g_frame_0 - frame-grasp
   g_mug_0 g_mug_1 - mug-grasp
   g_tool_0 - tool-grasp
 )
 (:predicates 
             (handempty)
             (holding ?o - item ?g - grasp)
             (stacked ?o - item ?t - item)
             (in ?o - item ?t - item)
             (on ?o - item ?t - item)
             (blocked-pick-bowl ?obj_bowl - bowl ?g_bowl - bowl-grasp)
             (blocked-stack-bowl-bowl ?held_bowl - bowl ?target_bowl - bowl ?g_bowl - bowl-grasp)
             (blocked-pick-frame ?obj_frame - frame ?g_frame - frame-grasp)
             (blocked-insert-frame-stand ?held_frame - frame ?target_stand - stand ?g_frame - frame-grasp)
             (blocked-pick-mug ?obj_mug - mug ?g_mug - mug-grasp)
             (blocked-insert-mug-cabinet ?held_mug - mug ?target_cabinet - cabinet ?g_mug - mug-grasp)
             (blocked-place-mug-bin ?held_mug - mug ?target_bin - bin ?g_mug - mug-grasp)
             (blocked-pick-tool ?obj_tool - tool ?g_tool - tool-grasp)
             (blocked-hang-tool-frame ?held_tool - tool ?target_frame - frame ?g_tool - tool-grasp)
 )
 (:action pick-bowl
  :parameters ( ?obj_bowl - bowl ?g_bowl - bowl-grasp)
  :precondition (and (handempty) (not (exists (?s - item)
 (or (in ?obj_bowl ?s) (on ?obj_bowl ?s)))) (not (blocked-pick-bowl ?obj_bowl ?g_bowl)))
  :effect (and (holding ?obj_bowl ?g_bowl) (not (handempty))))
 (:action stack-bowl-bowl
  :parameters ( ?held_bowl - bowl ?target_bowl - bowl ?g_bowl - bowl-grasp)
  :precondition (and (holding ?held_bowl ?g_bowl) (not (blocked-stack-bowl-bowl ?held_bowl ?target_bowl ?g_bowl)))
  :effect (and (stacked ?held_bowl ?target_bowl) (not (holding ?held_bowl ?g_bowl)) (handempty)))
 (:action pick-frame
  :parameters ( ?obj_frame - frame ?g_frame - frame-grasp)
  :precondition (and (handempty) (not (exists (?s - item)
 (or (in ?obj_frame ?s) (on ?obj_frame ?s)))) (not (blocked-pick-frame ?obj_frame ?g_frame)))
  :effect (and (holding ?obj_frame ?g_frame) (not (handempty))))
 (:action insert-frame-stand
  :parameters ( ?held_frame - frame ?target_stand - stand ?g_frame - frame-grasp)
  :precondition (and (holding ?held_frame ?g_frame) (not (blocked-insert-frame-stand ?held_frame ?target_stand ?g_frame)))
  :effect (and (in ?held_frame ?target_stand) (not (holding ?held_frame ?g_frame)) (handempty)))
 (:action pick-mug
  :parameters ( ?obj_mug - mug ?g_mug - mug-grasp)
  :precondition (and (handempty) (not (exists (?s - item)
 (or (in ?obj_mug ?s) (on ?obj_mug ?s)))) (not (blocked-pick-mug ?obj_mug ?g_mug)))
  :effect (and (holding ?obj_mug ?g_mug) (not (handempty))))
 (:action insert-mug-cabinet
  :parameters ( ?held_mug - mug ?target_cabinet - cabinet ?g_mug - mug-grasp)
  :precondition (and (holding ?held_mug ?g_mug) (= ?g_mug g_mug_0) (not (blocked-insert-mug-cabinet ?held_mug ?target_cabinet ?g_mug)))
  :effect (and (in ?held_mug ?target_cabinet) (not (holding ?held_mug ?g_mug)) (handempty)))
 (:action place-mug-bin
  :parameters ( ?held_mug - mug ?target_bin - bin ?g_mug - mug-grasp)
  :precondition (and (holding ?held_mug ?g_mug) (= ?g_mug g_mug_1) (not (blocked-place-mug-bin ?held_mug ?target_bin ?g_mug)))
  :effect (and (in ?held_mug ?target_bin) (not (holding ?held_mug ?g_mug)) (handempty)))
 (:action pick-tool
  :parameters ( ?obj_tool - tool ?g_tool - tool-grasp)
  :precondition (and (handempty) (not (exists (?s - item)
 (or (in ?obj_tool ?s) (on ?obj_tool ?s)))) (not (blocked-pick-tool ?obj_tool ?g_tool)))
  :effect (and (holding ?obj_tool ?g_tool) (not (handempty))))
 (:action hang-tool-frame
  :parameters ( ?held_tool - tool ?target_frame - frame ?g_tool - tool-grasp)
  :precondition (and (holding ?held_tool ?g_tool) (exists (?st - stand)
 (in ?target_frame ?st)) (not (blocked-hang-tool-frame ?held_tool ?target_frame ?g_tool)))
  :effect (and (on ?held_tool ?target_frame) (not (holding ?held_tool ?g_tool)) (handempty)))
)
