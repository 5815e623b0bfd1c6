"""CF-Gen: contact anchors, keyframe IK, locomotion, phase templates and the planner."""
