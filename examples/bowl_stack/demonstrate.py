"""The bowl-stacking demonstration, scripted as a teleoperator would move: pick ``bowl_top`` by its rim
from above, carry it over ``bowl_base`` and let it go just above where it nests.

Record it with::

    nodtamp record-demo examples/bowl_stack/demo.scene.json examples/bowl_stack/demonstrate.py \\
        --out domains/tabletop/demos

``demonstrate(view)`` yields commands; ``view`` shows the scene as the demonstrator sees it (object
poses, their shapes' frames, the object's pose in the hand once it is grasped). ``NAME``, ``SKILLS`` and
``GOAL`` name the demo, label its two skills (one per gripper switch: the close is the pick, the open
the stack) and say what the recording must achieve.
"""

from nodtamp.geometry import backed_off, invert_pose, lifted, make_pose
from nodtamp.tasks.demo_session import Grip, MoveBy, MoveTo

NAME = "bowl_stack"
SKILLS = ["bowl_rim_pick", "bowl_stack"]  # the second skill's type is its last word: "stack"
GOAL = [("stacked", "bowl_top", "bowl_base")]


def demonstrate(view):
    G = view.frame("bowl_top", "rim_grasp")  # TCP pinching the wall 1 cm below the rim, from above
    yield MoveTo(backed_off(G, 0.10), duration_s=2.5, joint_space=True)
    yield MoveTo(G, duration_s=1.5)
    yield Grip(close=True)
    yield MoveBy((0.0, 0.0, 0.15), duration_s=1.5)

    T_ee_top = view.T_ee_obj("bowl_top")  # where the bowl actually sits in the hand
    top, base = view.instance("bowl_top"), view.instance("bowl_base")
    T_world_base = view.T_world_obj("bowl_base")
    # Coaxial with the lower bowl, 1 cm above the height at which it nests (it drops in and centres
    # itself), keeping its heading. From higher up (2.5 cm) it sometimes bounced off the lower bowl's rim.
    T_goal = T_world_base @ make_pose(t=(0.0, 0.0, top.nesting_height(base) + 0.01))
    T_goal[:3, :3] = view.T_world_obj("bowl_top")[:3, :3]
    yield MoveTo(lifted(T_goal, 0.12) @ invert_pose(T_ee_top), duration_s=3.0, joint_space=True)
    yield MoveTo(T_goal @ invert_pose(T_ee_top), duration_s=2.0)
    yield Grip(close=False)
    yield MoveBy((0.0, 0.0, 0.12), duration_s=1.5)
