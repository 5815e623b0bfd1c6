"""What CF-Gen is asked to do, with no planner behind it: goals, the skill tables, the planner's config.

Pure (numpy only, no Drake, MuJoCo or torch), so the training env samples goals, reads the
templates and builds the scene's initial states with the very code the Drake diagram uses:

- `Goal`: one object-level goal (a meta-skill, an object, a target).
- `SKILLS`, `TEMPLATES`: each meta-skill's object kinds, and its phases with their hand contact flags.
- `HANDS_OFF`, `HANDS_ON`: the (left hand, right hand, left foot, right foot) contact flags of a
  phase with both feet down.
- `CfGenConfig`: the planner's ablation switches and limits.
- `object_states_from_scene`, `robot_state_from_scene`: a scene's initial states, at rest.

The planner itself is `oc_drake.planning.cfgen.CfGen` (it needs Drake for its keyframe IK).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from oc_drake.models.scene import SceneSpec
from oc_drake.planning.locomotion import StepLimits
from oc_drake.reference import MotionLimits
from oc_drake.state import ObjectStates, RobotState

FloatArray = NDArray[np.float64]

SKILLS: dict[str, tuple[str, ...]] = {
    "carry-box": ("box",),
    "relocate-ball": ("ball",),
    "push-suitcase": ("suitcase", "box"),
    "slide-box": ("box", "suitcase"),
    "kick-ball": ("ball",),
}
"""Each meta-skill and the object kinds it applies to."""

TEMPLATES: dict[str, tuple[tuple[str, tuple[bool, bool]], ...]] = {
    "carry-box": (
        ("approach", (False, False)), ("crouch_grasp", (False, False)), ("lift", (True, True)),
        ("transport", (True, True)), ("crouch_place", (True, True)), ("recover", (False, False)),
    ),
    "relocate-ball": (
        ("approach", (False, False)), ("crouch_grasp", (False, False)), ("lift", (True, True)),
        ("transport", (True, True)), ("crouch_place", (True, True)), ("recover", (False, False)),
    ),
    "push-suitcase": (
        ("approach", (False, False)), ("crouch_contact", (True, True)), ("push", (True, True)),
        ("recover", (False, False)),
    ),
    "slide-box": (("approach", (False, False)), ("slide", (False, False))),
    "kick-ball": (("approach", (False, False)), ("strike", (False, False)), ("recover", (False, False))),
}  # fmt: skip
"""Phase order and hand contact flags of each template (optional phases may be skipped: ``waypoint``,
``stand`` before, ``approach`` when already there). A push-suitcase plan is its template once or twice
in a row: one straight push, or two along adjacent faces' normals (`anchors.push_legs`)."""

HANDS_OFF = (False, False, True, True)
"""Contact flags (left hand, right hand, left foot, right foot) of a phase with the hands free and both feet down."""
HANDS_ON = (True, True, True, True)
"""Contact flags of a phase with both hands on the object and both feet down."""


@dataclass(frozen=True)
class Goal:
    """An object-level goal.

    Attributes:
        skill: one of `SKILLS`.
        object: the object's name in the scene.
        position: (2,) target x, y of the object's centre (for kick-ball: where the ball should go), m.
        yaw: target heading of the object, rad, or ``None`` to keep its heading relative to the robot.
        support: name of a static prop to place the object on (carry-box, relocate-ball), or ``None`` for the floor.
    """

    skill: str
    object: str
    position: FloatArray
    yaw: float | None = None
    support: str | None = None
    support_top: float | None = None
    """Height of the support's top, m; resolved by `CfGen.plan` from the current object states."""


@dataclass(frozen=True)
class CfGenConfig:
    """Planner switches (each is an ablation of the paper) and limits.

    Attributes:
        torso_adaptation: pelvis height and pitch follow the object (else fixed at standing).
        wrist_adaptation: palms turn to face the contact faces (else hand orientation is free).
        face_choice: choose the contact faces from the approach direction (else always the object's -x side).
        limits: per-DoF velocity, acceleration and jerk limits that time the phases.
        step_limits: footstep limits.
    """

    torso_adaptation: bool = True
    wrist_adaptation: bool = True
    face_choice: bool = True
    limits: MotionLimits = field(default_factory=MotionLimits)
    step_limits: StepLimits = field(default_factory=StepLimits)


def object_states_from_scene(scene: SceneSpec) -> ObjectStates:
    """The scene's movable objects at their initial poses, at rest."""
    movable = scene.movable_objects
    poses = np.array([[*o.pose.position, *o.pose.quaternion] for o in movable]).reshape(-1, 7)
    return ObjectStates(tuple(o.name for o in movable), poses, np.zeros((len(movable), 6)))


def robot_state_from_scene(scene: SceneSpec) -> RobotState:
    """The scene's initial robot state, at rest."""
    pose = scene.robot.base_pose()
    return RobotState.standing(scene.robot.joint_vector(), np.array(pose.position), np.array(pose.quaternion))


__all__: Sequence[str] = (
    "HANDS_OFF",
    "HANDS_ON",
    "SKILLS",
    "TEMPLATES",
    "CfGenConfig",
    "Goal",
    "object_states_from_scene",
    "robot_state_from_scene",
)
