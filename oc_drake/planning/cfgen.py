"""CF-Gen: the rule-based planner that turns an object-level goal into a `Reference`.

`CfGen.plan(robot, objects, goal)` instantiates the goal's meta-skill template (`SKILLS`) in the
current scene: contact anchors from the object's geometry (`anchors`), keyframes from Drake IK
(`ik`), footsteps for every walk (`locomotion`), interpolated and timed into one reference
(`reference.build_reference`). `replan` does the same from any state mid-skill: a carried
object keeps being carried; a dropped or displaced one is walked back to and grasped again.

Phase templates (the paper's appendix), each phase with its contact flags (hands / feet):

- carry-box, relocate-ball: approach, crouch_grasp, lift (hands on), transport (hands on),
  crouch_place (hands on), recover.
- push-suitcase: approach (to 0.4 m behind the push face), crouch_contact (hands on), align
  (hands on, turning so the goal lies ahead), push (hands on), recover.
- slide-box: approach (to 0.2 m behind), slide (right foot on the box).
- kick-ball: approach, strike (right foot on the ball for the contact frames), recover.

A walk whose path is blocked by the object itself first goes to a waypoint beside it (phase
``waypoint``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.kinematics import ForwardKinematics, standing_base_height
from oc_drake.models import g1
from oc_drake.models.objects import object_primitives
from oc_drake.models.scene import SceneSpec
from oc_drake.planning.anchors import (
    PRE_GRASP_CLEARANCE,
    SQUEEZE_DEPTH,
    HandAnchor,
    ObjectGeometry,
    grasp_anchor,
    half_depth,
    heading,
    hold_distance,
    kick_anchor,
    push_anchor,
    slide_anchor,
)
from oc_drake.planning.goals import (
    HANDS_OFF,
    HANDS_ON,
    SKILLS,
    TEMPLATES,
    CfGenConfig,
    Goal,
    object_states_from_scene,
    robot_state_from_scene,
)
from oc_drake.planning.ik import PALM_NORMAL, PALM_TANGENT, HandTarget, KeyframeSolver, KeyframeTargets
from oc_drake.planning.legs import solve_leg
from oc_drake.planning.locomotion import Stance, feet_positions, walk_phases
from oc_drake.reference import Keyframe, Phase, Reference, build_reference, hold_reference, transform_reference
from oc_drake.spatial import quat_multiply, quat_to_rotation, yaw_of_rotation, yaw_quaternion, yaw_rotation
from oc_drake.state import ObjectStates, RobotState

FloatArray = NDArray[np.float64]
PELVIS_BACK = 0.15
"""How far behind the feet's midpoint a two-handed keyframe may put the pelvis, m (to keep the centre of mass over the feet)."""

CARRY_PALM_HEIGHT = 0.85
"""Palm height while carrying, m."""
LIFT_CLEARANCE = 0.10
"""Minimum rise of a lifted object above where it was, m."""
HANDS_AT_OBJECT = 0.1
"""The hands' midpoint within this much (m) beyond an object's largest half extent from its centre: the hands are at it."""
RELEASE_FALLBACKS: tuple[tuple[float, bool], ...] = (
    (PRE_GRASP_CLEARANCE, True),
    (PRE_GRASP_CLEARANCE / 2, True),
    (PRE_GRASP_CLEARANCE / 2, False),
)
"""(clearance m, balanced) of the release keyframes tried in turn after a place (see `CfGen._release_keyframe`)."""
MAX_GRASP_HEIGHT = 1.25
"""Highest palm target the G1 can reach, m; above it a plan is refused before any IK."""
NOMINAL_HEIGHT = standing_base_height(g1.NOMINAL_POSES[g1.DEFAULT_POSE])
"""Pelvis height of the nominal standing pose with the soles on the floor, m."""
SUPPORT_CLEARANCE = 0.12
"""How far outside a table's or shelf's footprint the pelvis stands, m (room for the feet and knees)."""
STAND_TOLERANCE = 0.12
"""Largest joint deviation from the nominal pose (rad) that still counts as standing."""


def _yaw_of_quat(q: FloatArray) -> float:
    return float(yaw_of_rotation(quat_to_rotation(q)))


def _pose(position: FloatArray, yaw: float) -> FloatArray:
    return np.concatenate([position, yaw_quaternion(yaw)])


class CfGen:
    """The planner for one scene (its static props are obstacles and supports).

    Args:
        scene: the scene (object kinds, sizes and the static props).
        config: the planner switches and limits.
        warm: solve the canned crouch postures (the IK restarts) now, about 40 ms, rather than
            during the first plan that needs them.
    """

    def __init__(self, scene: SceneSpec, config: CfGenConfig | None = None, *, warm: bool = True) -> None:
        self.scene = scene
        self.config = config or CfGenConfig()
        self.ik = KeyframeSolver()
        self._feet_fk = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))
        self._hands_fk = ForwardKinematics((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY))
        self._crouch_cache: list[Keyframe] | None = None
        if warm:
            self._crouch_guesses(Keyframe(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(g1.NUM_JOINTS), np.zeros((1, 7))))

    # ------------------------------------------------------------------------------------------
    # Public API

    def plan(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int = 0) -> Reference:
        """A reference that executes ``goal`` from the robot and objects as they are now.

        The planning itself runs in the frame of the robot's pelvis (its x, y and yaw), and the
        result is moved back to the world: the same scene moved rigidly about z plans the same
        motion, so its contact flow (in the torso-yaw frame) is the same.
        """
        self._check_goal(goal, objects)
        goal = replace(goal, support_top=self.support_height(goal, objects))
        return self._in_local_frame(robot, objects, goal, lambda r, o, g: self._plan_local(r, o, g, stage=stage))

    def _in_local_frame(self, robot: RobotState, objects: ObjectStates, goal: Goal, fn) -> Reference:  # type: ignore[no-untyped-def]
        yaw = _yaw_of_quat(robot.base_quaternion)
        origin = np.array([robot.base_position[0], robot.base_position[1], 0.0])
        c, s = np.cos(-yaw), np.sin(-yaw)
        Rl = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        ql = yaw_quaternion(-yaw)
        # Inputs in the local frame are rounded to 1e-12: a scene moved about z then poses a
        # bit-identical problem (SNOPT stopped at its iteration limit is sensitive to the last bit).
        local_robot = RobotState(
            _snap((robot.base_position - origin) @ Rl.T),
            _snap(_canonical(quat_multiply(ql, robot.base_quaternion))),
            robot.base_linear_velocity @ Rl.T,
            robot.base_angular_velocity @ Rl.T,
            robot.joint_positions,
            robot.joint_velocities,
        )
        poses = objects.poses.copy()
        poses[:, :3] = _snap((poses[:, :3] - origin) @ Rl.T)
        poses[:, 3:] = _snap(_canonical(quat_multiply(ql, poses[:, 3:])))
        local_objects = ObjectStates(objects.names, poses, objects.velocities)
        local_goal = replace(
            goal,
            position=_snap((np.asarray(goal.position[:2], dtype=float) - origin[:2]) @ Rl[:2, :2].T),
            yaw=None if goal.yaw is None else float(_snap(np.array(_wrap(goal.yaw - yaw)))),
        )
        return transform_reference(fn(local_robot, local_objects, local_goal), yaw, origin)

    def _plan_local(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int) -> Reference:
        obj = self._geometry(goal, objects)
        start = Keyframe(
            robot.base_position.copy(),
            robot.base_quaternion.copy(),
            robot.joint_positions.copy(),
            objects.pose(goal.object)[None].copy(),
        )
        phases = self._standing_phases(start)
        current = phases[-1].end if phases else start
        if goal.skill in ("carry-box", "relocate-ball"):
            phases += self._carry(current, obj, goal)
        elif goal.skill == "push-suitcase":
            phases += self._push(current, obj, goal)
        elif goal.skill == "slide-box":
            phases += self._slide(current, obj, goal)
        else:
            phases += self._kick(current, obj, goal)
        return build_reference(start, phases, limits=self.config.limits, object_names=(goal.object,), stage=stage)

    def stand_up(self, robot: RobotState, objects: ObjectStates, object_name: str, *, stage: int = 0) -> Reference:
        """From where the robot is, hands off, up to the nominal standing posture (one frame if it already stands).

        What CF-Gen plans when the task completes: a robot that finished a place crouched, or had a
        replan find its task already done mid-motion, stands up rather than freezing where it was.
        """
        start = Keyframe(
            robot.base_position.copy(),
            robot.base_quaternion.copy(),
            robot.joint_positions.copy(),
            objects.pose(object_name)[None].copy(),
        )
        phases = self._let_go(start, object_name)
        phases += self._standing_phases(phases[-1].end if phases else start)
        if not phases:
            return hold_reference(start, 1, object_names=(object_name,))
        return build_reference(start, phases, limits=self.config.limits, object_names=(object_name,), stage=stage)

    def _let_go(self, start: Keyframe, object_name: str) -> list[Phase]:
        """A release before standing up when the palms are still at the object (none otherwise, or if out of reach).

        A task can complete while the hands still touch the object (a replan finds the box on its
        target mid-place); standing straight up from there drags the box along (seen in physics:
        the task undone by its own stand-up).
        """
        spec = self.scene.object(object_name)
        pose = start.object_poses[0]
        obj = ObjectGeometry.from_pose(spec.kind, pose, np.array(spec.half_extents))
        yaw = _yaw_of_quat(start.pelvis_quaternion)
        at = self._anchor_at_palms(start, yaw)
        if not self._at_object((at.left_palm + at.right_palm) / 2, obj):
            return []
        try:
            return [Phase("recover", self._release_keyframe(start, yaw, at, skill="stand", object_pose=pose), HANDS_OFF)]
        except PlanningError:
            return []  # stand up as the hands are: a failed release is no reason not to stand

    def replan(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int = 0) -> Reference:
        """A new plan from any state mid-skill.

        A carried object (held between the hands, off its support) is carried on to the goal;
        anything else (dropped, displaced, not yet reached) is planned from the start of the
        template, from where the robot stands now.
        """
        obj = self._check_goal(goal, objects)
        goal = replace(goal, support_top=self.support_height(goal, objects))
        if goal.skill in ("carry-box", "relocate-ball") and self._holding(robot, obj):

            def carry_on(r: RobotState, o: ObjectStates, g: Goal) -> Reference:
                start = Keyframe(
                    r.base_position.copy(), r.base_quaternion.copy(), r.joint_positions.copy(), o.pose(g.object)[None].copy()
                )
                phases = self._carry_from_held(start, self._geometry(g, o), g)
                return build_reference(start, phases, limits=self.config.limits, object_names=(g.object,), stage=stage)

            return self._in_local_frame(robot, objects, goal, carry_on)
        return self.plan(robot, objects, goal, stage=stage)

    # ------------------------------------------------------------------------------------------
    # Checks

    def _check_goal(self, goal: Goal, objects: ObjectStates) -> ObjectGeometry:
        if goal.skill not in SKILLS:
            raise PlanningError(f"skill: unknown skill {goal.skill!r} (known: {', '.join(SKILLS)})")
        try:
            spec = self.scene.object(goal.object)
        except KeyError:
            raise PlanningError(f"{goal.skill}: no object {goal.object!r} in the scene") from None
        if spec.kind not in SKILLS[goal.skill]:
            raise PlanningError(
                f"{goal.skill}: object {goal.object!r} is a {spec.kind}; the skill applies to {', '.join(SKILLS[goal.skill])}"
            )
        pose = objects.pose(goal.object)
        if not np.all(np.isfinite(pose)) or not np.all(np.isfinite(goal.position)):
            raise PlanningError(f"{goal.skill}: non-finite object pose or goal")
        obj = self._geometry(goal, objects)
        self._check_target_free(goal, obj)
        return obj

    def _geometry(self, goal: Goal, objects: ObjectStates) -> ObjectGeometry:
        spec = self.scene.object(goal.object)
        return ObjectGeometry.from_pose(spec.kind, objects.pose(goal.object), np.array(spec.half_extents))

    def support_height(self, goal: Goal, objects: ObjectStates | None = None) -> float:
        """Top of the goal's support (0 for the floor), m; a movable support is read from ``objects``."""
        if goal.support_top is not None:
            return goal.support_top
        if goal.support is None:
            return 0.0
        try:
            prop = self.scene.object(goal.support)
        except KeyError:
            raise PlanningError(f"{goal.skill}: no support {goal.support!r} in the scene") from None
        if goal.support == goal.object:
            raise PlanningError(f"{goal.skill}: the object cannot be its own support")
        z = prop.pose.position[2]
        if prop.movable and objects is not None and goal.support in objects.names:
            z = float(objects.pose(goal.support)[2])
        return float(z + prop.half_extents[2])

    def _check_target_free(self, goal: Goal, obj: ObjectGeometry) -> None:
        """Refuse a target whose placed object would overlap a static prop (a wall, the inside of a table)."""
        z_bottom = self.support_height(goal) if goal.skill in ("carry-box", "relocate-ball") else 0.0
        lo_z, hi_z = z_bottom + 0.01, z_bottom + obj.height - 0.01
        r = float(np.max(obj.half_extents[:2]))
        for prop in self.scene.objects:
            if prop.movable or prop.name == goal.support:
                continue
            R = prop.pose.rotation
            # Check the prop's parts (a shelf's board and panels), not its bounding box: under a shelf is free.
            for part in object_primitives(prop.kind, prop.size):
                h = np.array(part.size) / 2 if part.kind == "box" else np.full(3, part.size[0])
                centre = np.array(prop.pose.position) + R @ np.array(part.position)
                local = R.T @ (np.array([goal.position[0], goal.position[1], centre[2]]) - centre)
                inside_xy = abs(local[0]) < h[0] + r * 0.5 and abs(local[1]) < h[1] + r * 0.5
                if inside_xy and lo_z < centre[2] + h[2] and hi_z > centre[2] - h[2]:
                    raise PlanningError(
                        f"{goal.skill}: target ({goal.position[0]:.2f}, {goal.position[1]:.2f}) lies inside {prop.kind} {prop.name!r}"
                    )

    # ------------------------------------------------------------------------------------------
    # Shared pieces

    def _feet(self, kf: Keyframe) -> tuple[FloatArray, FloatArray]:
        return feet_positions(kf)

    def _walk(
        self, start: Keyframe, stance: Stance, *, name: str, carried: bool = False, hands: tuple[bool, bool] = (False, False)
    ) -> list[Phase]:
        return walk_phases(
            start, self._feet(start), stance, limits=self.config.step_limits, carried=(carried,), hand_contacts=hands, name=name
        )

    def _pelvis_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        if self.config.torso_adaptation:
            return (0.40, 0.80), (-0.1, 0.7)
        h = float(NOMINAL_HEIGHT)
        return (h - 0.005, h + 0.005), (0.0, 0.0)

    def _hands_keyframe(
        self,
        guess: Keyframe,
        yaw: float,
        anchor: HandAnchor,
        *,
        skill: str,
        phase: str,
        object_pose: FloatArray,
        feet: Keyframe | None = None,
        alternatives: Sequence[Keyframe] = (),
        upright: bool = False,
        roll_optional: bool = False,
        balanced: bool = False,
    ) -> Keyframe:
        """A two-handed keyframe; feet stay where they are in ``feet`` (default ``guess``).

        ``alternatives`` are further initial guesses tried when SNOPT does not converge from
        ``guess`` in its 20 iterations; ``upright`` holds the pelvis near standing (a carry posture).
        With ``roll_optional``, a keyframe whose hands cannot keep the anchor's roll (its
        ``tangents``) is solved without it rather than refused (used for putting an object down).
        ``balanced`` keeps the centre of mass over the feet, letting the pelvis sit up to
        `PELVIS_BACK` behind them (the carry's crouches; a push leans on the object instead).
        """
        left_foot, right_foot = self._feet(feet if feet is not None else guess)
        # The pelvis stands between the feet, wherever the walk actually put them.
        stance_xy = (left_foot[:2] + right_foot[:2]) / 2
        height, pitch = self._pelvis_bounds()
        if upright:
            height, pitch = (
                (max(height[0], NOMINAL_HEIGHT - 0.06), min(height[1], NOMINAL_HEIGHT + 0.01)),
                (max(pitch[0], -0.05), min(pitch[1], 0.2)),
            )
        wrist = self.config.wrist_adaptation
        foot_yaw = np.array([yaw, yaw])
        targets = KeyframeTargets(
            stance_xy=stance_xy,
            yaw=yaw,
            left_foot=left_foot,
            right_foot=right_foot,
            foot_yaw=foot_yaw,
            hands=(
                HandTarget(
                    anchor.left_palm,
                    anchor.left_normal if wrist else None,
                    anchor.tangents[0] if wrist and anchor.tangents is not None else None,
                ),
                HandTarget(
                    anchor.right_palm,
                    anchor.right_normal if wrist else None,
                    anchor.tangents[1] if wrist and anchor.tangents is not None else None,
                ),
            ),
            pelvis_height=height,
            pelvis_pitch=pitch,
            balanced=balanced,
            pelvis_back=PELVIS_BACK if balanced else 0.0,
        )
        error: PlanningError | None = None
        fallbacks = (
            [*alternatives, *self._crouch_guesses(guess), self._nominal_at(guess)]
            if not upright or alternatives
            else [self._nominal_at(guess)]
        )
        for candidate in (guess, *fallbacks):
            start = Keyframe(
                np.array([*stance_xy, candidate.pelvis_position[2]]),
                candidate.pelvis_quaternion,
                candidate.joint_positions,
                candidate.object_poses,
            )
            try:
                return self.ik.solve(targets, start, skill=skill, phase=phase, object_poses=object_pose[None])
            except PlanningError as e:
                error = e
        if anchor.tangents is not None and roll_optional:
            # The hands' roll could not be held here (4 of 50 carry-box places, measured): solve without it.
            return self._hands_keyframe(
                guess, yaw, replace(anchor, tangents=None), skill=skill, phase=phase, object_pose=object_pose,
                feet=feet, alternatives=alternatives, upright=upright, balanced=balanced,
            )  # fmt: skip
        assert error is not None
        raise error

    @staticmethod
    def _nominal_at(kf: Keyframe) -> Keyframe:
        return Keyframe(kf.pelvis_position, kf.pelvis_quaternion, g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(), kf.object_poses)

    def _crouch_guesses(self, feet: Keyframe) -> list[Keyframe]:
        """Crouched postures (palms low in front) to restart IK from when a warm start does not converge."""
        if self._crouch_cache is None:
            cache: list[Keyframe] = []
            yaw = 0.0
            kf = Keyframe(
                np.array([0.0, 0.0, NOMINAL_HEIGHT]),
                yaw_quaternion(yaw),
                g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(),
                np.zeros((1, 7)),
            )
            for z, x in ((0.6, 0.35), (0.4, 0.38), (0.22, 0.40), (0.14, 0.42)):
                anchor = HandAnchor(
                    np.array([1.0, 0.0]),
                    np.zeros(2),
                    np.array([x, 0.17, z]),
                    np.array([x, -0.17, z]),
                    np.array([0.0, -1.0, 0.0]),
                    np.array([0.0, 1.0, 0.0]),
                    1,
                )
                self._crouch_cache = []  # no fallbacks while building the fallbacks
                try:
                    kf = self._hands_keyframe(
                        kf, yaw, anchor, skill="crouch", phase="guess", object_pose=np.zeros(7), balanced=True
                    )
                    cache.append(kf)
                except PlanningError:
                    break
            self._crouch_cache = cache
        return [
            Keyframe(k.pelvis_position, k.pelvis_quaternion, k.joint_positions, feet.object_poses) for k in self._crouch_cache
        ]

    def _stand_keyframe(self, guess: Keyframe, *, skill: str, phase: str, object_pose: FloatArray | None = None) -> Keyframe:
        """Standing in the nominal posture with the feet where they are (feet-only IK)."""
        left_foot, right_foot = self._feet(guess)
        yaw = _yaw_of_quat(guess.pelvis_quaternion)
        mid = (left_foot[:2] + right_foot[:2]) / 2
        h = float(NOMINAL_HEIGHT)
        targets = KeyframeTargets(
            stance_xy=mid, yaw=yaw, left_foot=left_foot, right_foot=right_foot, foot_yaw=np.array([yaw, yaw]),
            pelvis_height=(h - 0.02, h + 0.005), pelvis_pitch=(-0.05, 0.05),
        )  # fmt: skip
        nominal = Keyframe(np.array([*mid, h]), yaw_quaternion(yaw), g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(), guess.object_poses)
        poses = guess.object_poses if object_pose is None else object_pose[None]
        return self.ik.solve(targets, nominal, skill=skill, phase=phase, object_poses=poses)

    def _standing_phases(self, start: Keyframe) -> list[Phase]:
        """A ``stand`` phase when the robot is not in its nominal standing posture."""
        deviation = float(np.max(np.abs(start.joint_positions - g1.NOMINAL_POSES[g1.DEFAULT_POSE])))
        if deviation <= STAND_TOLERANCE and abs(start.pelvis_position[2] - NOMINAL_HEIGHT) < 0.03:
            return []
        return [Phase("stand", self._stand_keyframe(start, skill="stand", phase="stand"), HANDS_OFF)]

    def _approach(self, start: Keyframe, obj: ObjectGeometry, stance: Stance, *, name: str = "approach") -> list[Phase]:
        """Walk to ``stance``, around the object through a waypoint when it lies on the straight path."""
        p0 = (self._feet(start)[0][:2] + self._feet(start)[1][:2]) / 2
        waypoint = self._waypoint(p0, stance.position, obj)
        phases: list[Phase] = []
        current = start
        if waypoint is not None:
            direction = stance.position - waypoint
            phases += self._walk(current, Stance(waypoint, heading(direction)), name="waypoint")
            current = phases[-1].end if phases else current
        phases += self._walk(current, stance, name=name)
        return phases

    @staticmethod
    def _waypoint(start: FloatArray, goal: FloatArray, obj: ObjectGeometry) -> FloatArray | None:
        """A point beside the object when the straight walk from ``start`` to ``goal`` would cross it."""
        clearance = float(np.linalg.norm(obj.half_extents[:2])) + 0.30
        d = goal - start
        length = float(np.linalg.norm(d))
        if length < 1e-6:
            return None
        u = d / length
        c = obj.position[:2] - start
        along = float(c @ u)
        if along <= 0.0 or along >= length:
            return None
        lateral = c - along * u
        if float(np.linalg.norm(lateral)) >= clearance:
            return None
        side = np.array([-u[1], u[0]])
        sign = -1.0 if float(lateral @ side) > 0 else 1.0
        return obj.position[:2] + sign * side * clearance

    # ------------------------------------------------------------------------------------------
    # carry-box, relocate-ball

    def _grasp_anchor(self, obj: ObjectGeometry, robot_xy: FloatArray, skill: str) -> HandAnchor:
        if self.config.face_choice:
            return grasp_anchor(obj, robot_xy, skill=skill)
        # Ablation: always approach along the object's +x axis (stand on its -x side).
        fake_robot = obj.position[:2] - obj.axis(0) * 2.0
        return grasp_anchor(obj, fake_robot, skill=skill)

    def _carry(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        skill = goal.skill
        robot_xy = start.pelvis_position[:2]
        anchor = self._grasp_anchor(obj, robot_xy, skill)
        if anchor.left_palm[2] > MAX_GRASP_HEIGHT:
            raise PlanningError(
                f"{skill}: phase crouch_grasp: the grasp is {anchor.left_palm[2]:.2f} m high, above the {MAX_GRASP_HEIGHT} m the G1 reaches"
            )
        object_pose = start.object_poses[0]
        stance_xy = self._clear_of_support(anchor.stance, anchor.approach, obj.position, self._support_under(obj))
        anchor = replace(anchor, stance=stance_xy)
        phases = self._approach(start, obj, Stance(anchor.stance, anchor.yaw))
        current = phases[-1].end if phases else start
        stance_xy, yaw = anchor.stance, anchor.yaw
        pre = self._hands_keyframe(
            current,
            yaw,
            anchor.offset(PRE_GRASP_CLEARANCE),
            skill=skill,
            phase="crouch_grasp",
            object_pose=object_pose,
            balanced=True,
        )
        grasp = self._hands_keyframe(pre, yaw, anchor, skill=skill, phase="crouch_grasp", object_pose=object_pose, balanced=True)
        phases += [Phase("crouch_grasp", pre, HANDS_OFF), Phase("crouch_grasp", grasp, HANDS_OFF)]
        # Lift: the palms (and the object between them) rise to the carry height, closer to the body.
        mid = (anchor.left_palm + anchor.right_palm) / 2
        rel = object_pose[:3] - mid  # object centre relative to the palms' midpoint
        lift_height = max(CARRY_PALM_HEIGHT, mid[2] + LIFT_CLEARANCE)
        depth = half_depth(obj, anchor.approach)
        new_mid = np.array([*(stance_xy + anchor.approach * hold_distance(lift_height, depth)), lift_height])
        shift = new_mid - mid
        lift_anchor = HandAnchor(
            anchor.approach,
            stance_xy,
            anchor.left_palm + shift,
            anchor.right_palm + shift,
            anchor.left_normal,
            anchor.right_normal,
            anchor.face_axis,
            # Held from here on: the hands keep their roll (a box between two palms turns with them; a ball may).
            None if obj.kind == "ball" else self._tangents(grasp),
        )
        lifted_pose = np.concatenate([object_pose[:3] + shift, object_pose[3:]])
        lift = self._hands_keyframe(
            grasp, yaw, lift_anchor, skill=skill, phase="lift", object_pose=lifted_pose, upright=True, balanced=True
        )
        phases.append(Phase("lift", lift, HANDS_ON))
        phases += self._transport_and_place(lift, obj, goal, lift_anchor, rel, crouch=grasp)
        return phases

    def _transport_and_place(
        self, lift: Keyframe, obj: ObjectGeometry, goal: Goal, held: HandAnchor, rel: FloatArray, crouch: Keyframe | None = None
    ) -> list[Phase]:
        """From holding the object (palms at ``held``), walk to the goal, put it down, let go, stand.

        ``crouch`` (the grasp keyframe, when known) is a second initial guess for the place keyframe.
        """
        skill = goal.skill
        yaw0 = held.yaw
        object_pose = lift.object_poses[0]
        obj_yaw = _yaw_of_quat(object_pose[3:])
        turn = 0.0 if goal.yaw is None else _wrap(goal.yaw - obj_yaw)
        target_xy = np.asarray(goal.position[:2], dtype=float)
        if goal.yaw is None:
            direction = target_xy - lift.pelvis_position[:2]
            if np.linalg.norm(direction) > 0.3:
                turn = _wrap(heading(direction) - yaw0)
        yaw = yaw0 + turn
        approach = np.array([np.cos(yaw), np.sin(yaw)])
        R = yaw_rotation(turn)
        # The palms relative to the object, rotated with it.
        mid = (held.left_palm + held.right_palm) / 2
        support = self.support_height(goal)  # resolved into goal.support_top by plan()
        centre = np.array([*target_xy, support + obj.height / 2])
        place_mid = centre - R @ rel
        if place_mid[2] < 0.08:
            raise PlanningError(f"{skill}: phase crouch_place: the palms would be {place_mid[2]:.2f} m high")
        left = place_mid + R @ (held.left_palm - mid)
        right = place_mid + R @ (held.right_palm - mid)
        stance_xy = place_mid[:2] - approach * hold_distance(float(place_mid[2]), half_depth(obj, held.approach))
        support_spec = self.scene.object(goal.support) if goal.support is not None else None
        if support_spec is not None and not support_spec.movable:
            stance_xy = self._clear_of_support(stance_xy, approach, place_mid, support_spec)
        tangents = None if held.tangents is None else held.tangents @ R.T
        place_anchor = HandAnchor(
            approach, stance_xy, left, right, R @ held.left_normal, R @ held.right_normal, held.face_axis, tangents
        )
        # Transport: walk (object carried rigidly) to the place stance.
        phases = self._walk(lift, Stance(stance_xy, yaw), name="transport", carried=True, hands=(True, True))
        current = phases[-1].end if phases else lift
        placed_pose = _pose(centre, _yaw_of_quat(object_pose[3:]) + turn)
        alternatives = [crouch] if crouch is not None else []
        place = self._hands_keyframe(
            current,
            yaw,
            place_anchor,
            skill=skill,
            phase="crouch_place",
            object_pose=placed_pose,
            alternatives=alternatives,
            roll_optional=True,
            balanced=True,
        )
        phases.append(Phase("crouch_place", place, HANDS_ON))
        release = self._release_keyframe(place, yaw, place_anchor, skill=skill, object_pose=placed_pose)
        stand = self._stand_keyframe(release, skill=skill, phase="recover", object_pose=placed_pose)
        phases += [Phase("recover", release, HANDS_OFF), Phase("recover", stand, HANDS_OFF)]
        return phases

    def _release_keyframe(
        self, place: Keyframe, yaw: float, anchor: HandAnchor, *, skill: str, object_pose: FloatArray
    ) -> Keyframe:
        """The hands let go after a place: the palms `PRE_GRASP_CLEARANCE` back out along their normals.

        From a posture physics left the robot in (a replan while holding: the hands at different
        heights, the box turned in them), that release can be out of reach; then the palms back out
        by half as much, and last without the centre of mass held over the feet (the box still
        stands on its support, and the hands are about to leave it).
        """
        error: PlanningError | None = None
        for clearance, balanced in RELEASE_FALLBACKS:
            try:
                return self._hands_keyframe(
                    place, yaw, replace(anchor.offset(clearance), tangents=None), skill=skill, phase="recover",
                    object_pose=object_pose, balanced=balanced,
                )  # fmt: skip
            except PlanningError as e:
                error = error or e
        assert error is not None
        raise error

    def _support_under(self, obj: ObjectGeometry):  # type: ignore[no-untyped-def]
        """The static prop the object rests on (its top within 2 cm of the object's bottom, under its centre), if any."""
        for prop in self.scene.objects:
            if prop.movable:
                continue
            top = prop.pose.position[2] + prop.half_extents[2]
            local = prop.pose.rotation.T @ (obj.position - np.array(prop.pose.position))
            if abs(top - obj.bottom) < 0.02 and abs(local[0]) <= prop.half_extents[0] and abs(local[1]) <= prop.half_extents[1]:
                return prop
        return None

    @staticmethod
    def _clear_of_support(stance_xy: FloatArray, approach: FloatArray, centre: FloatArray, prop) -> FloatArray:  # type: ignore[no-untyped-def]
        """``stance_xy`` moved back along ``-approach`` until the pelvis is `SUPPORT_CLEARANCE` outside the prop's footprint.

        A table or shelf under the object must not be where the robot's legs are; the hands then reach
        further, and the keyframe IK refuses a stance it cannot reach from.
        """
        if prop is None:
            return stance_xy
        R = prop.pose.rotation[:2, :2]
        h = np.array(prop.half_extents[:2])
        c = R.T @ (np.asarray(centre[:2]) - np.array(prop.pose.position[:2]))  # object centre, prop frame
        d = R.T @ (-np.asarray(approach))  # backwards, prop frame
        with np.errstate(divide="ignore"):
            t = np.where(np.abs(d) > 1e-9, (np.sign(d) * h - c) / d, np.inf)
        exit_distance = float(np.min(t))  # where the backward ray leaves the footprint
        required = exit_distance + SUPPORT_CLEARANCE
        current = float((np.asarray(centre[:2]) - stance_xy) @ approach)
        return stance_xy if current >= required else np.asarray(centre[:2]) - approach * required

    @staticmethod
    def _at_object(point: FloatArray, obj: ObjectGeometry) -> bool:
        """Whether ``point`` (the hands' midpoint) lies within `HANDS_AT_OBJECT` of the object's largest half extent."""
        return float(np.linalg.norm(point - obj.position)) < float(np.max(obj.half_extents)) + HANDS_AT_OBJECT

    def _anchor_at_palms(self, kf: Keyframe, yaw: float, tangents: FloatArray | None = None) -> HandAnchor:
        """The hands' anchor where the palms of ``kf`` are, their normals level and across, each toward the other."""
        left, right = self._palms(kf)
        lateral = left - right
        lateral[2] = 0.0
        n = lateral / max(float(np.linalg.norm(lateral)), 1e-9)
        return HandAnchor(np.array([np.cos(yaw), np.sin(yaw)]), kf.pelvis_position[:2], left, right, -n, n, -1, tangents)

    def _holding(self, robot: RobotState, obj: ObjectGeometry) -> bool:
        """Whether the object sits between the hands, off the floor (what a replan carries on from)."""
        p, _ = self._hands_fk(robot.base_position, robot.base_quaternion, robot.joint_positions)
        lifted = obj.bottom > 0.05
        return self._at_object(p.mean(axis=0), obj) and lifted

    def _carry_from_held(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        yaw = _yaw_of_quat(start.pelvis_quaternion)
        at = self._anchor_at_palms(start, yaw, None if obj.kind == "ball" else self._tangents(start))
        n = at.right_normal
        # The palms stand on the faces now (the object stops them); aim them SQUEEZE_DEPTH further in,
        # as the grasp did, or the replanned carry holds the object by feedforward alone.
        left, right = at.left_palm - SQUEEZE_DEPTH * n, at.right_palm + SQUEEZE_DEPTH * n
        held = replace(at, left_palm=left, right_palm=right)
        rel = start.object_poses[0, :3] - (left + right) / 2
        try:
            regrip = self._hands_keyframe(
                start, yaw, held, skill=goal.skill, phase="transport", object_pose=start.object_poses[0], upright=True,
                roll_optional=True, balanced=True,
            )  # fmt: skip
        except PlanningError:
            # The squeeze cannot be re-aimed from this posture: carry on as the hands are (the
            # executor's squeeze feedforward still presses), rather than not replanning at all.
            return self._transport_and_place(start, obj, goal, replace(held, left_palm=left + SQUEEZE_DEPTH * n,
                                             right_palm=right - SQUEEZE_DEPTH * n), rel)  # fmt: skip
        return [Phase("transport", regrip, HANDS_ON), *self._transport_and_place(regrip, obj, goal, held, rel)]

    # ------------------------------------------------------------------------------------------
    # push-suitcase

    def _push(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        skill = goal.skill
        anchor = push_anchor(obj, np.asarray(goal.position[:2], dtype=float), skill=skill)
        yaw = anchor.yaw
        object_pose = start.object_poses[0]
        phases = self._approach(start, obj, Stance(anchor.pre_contact_stance, yaw))
        current = phases[-1].end if phases else start
        step_in = self._walk(current, Stance(anchor.contact_stance, yaw), name="crouch_contact")
        phases += step_in
        current = step_in[-1].end if step_in else current
        normal = np.array([*anchor.direction, 0.0])
        hands = HandAnchor(anchor.direction, anchor.contact_stance, anchor.left_palm, anchor.right_palm, normal, normal, -1)
        pre = self._hands_keyframe(
            current,
            yaw,
            hands.offset(PRE_GRASP_CLEARANCE),
            skill=skill,
            phase="crouch_contact",
            object_pose=object_pose,
        )
        # Push walking upright when the hands allow it: a crouched, pitched pelvis leaves the legs little reach.
        try:
            contact = self._hands_keyframe(
                pre, yaw, hands, skill=skill, phase="crouch_contact", object_pose=object_pose, upright=True
            )
        except PlanningError:
            contact = self._hands_keyframe(pre, yaw, hands, skill=skill, phase="crouch_contact", object_pose=object_pose)
        phases += [Phase("crouch_contact", pre, HANDS_OFF), Phase("crouch_contact", contact, HANDS_ON)]
        current = contact
        pelvis = contact.pelvis_position[:2].copy()
        target = np.asarray(goal.position[:2], dtype=float)
        # Align: turn (with the suitcase) until the goal lies straight ahead of the pelvis.
        to_goal = target - pelvis
        ahead = float(np.linalg.norm(obj.position[:2] - pelvis))
        if np.linalg.norm(to_goal) <= ahead:
            raise PlanningError(f"{skill}: the goal is behind the push face; choose a goal beyond the suitcase")
        turn = _wrap(heading(to_goal) - yaw)
        if abs(turn) > math.radians(1):
            align = self._walk(current, Stance(pelvis, yaw + turn), name="align", carried=True, hands=(True, True))
            phases += align
            current = align[-1].end if align else current
            yaw += turn
        distance = float(np.linalg.norm(to_goal)) - ahead
        heading_vec = np.array([np.cos(yaw), np.sin(yaw)])
        push = self._walk(current, Stance(pelvis + heading_vec * distance, yaw), name="push", carried=True, hands=(True, True))
        phases += push
        current = push[-1].end if push else current
        final_pose = current.object_poses[0]
        release_anchor = HandAnchor(
            heading_vec,
            current.pelvis_position[:2],
            *self._palms(current),
            np.array([*heading_vec, 0.0]),
            np.array([*heading_vec, 0.0]),
            -1,
        )
        release = self._hands_keyframe(
            current,
            yaw,
            release_anchor.offset(0.08),
            skill=skill,
            phase="recover",
            object_pose=final_pose,
        )
        stand = self._stand_keyframe(release, skill=skill, phase="recover", object_pose=final_pose)
        phases += [Phase("recover", release, HANDS_OFF), Phase("recover", stand, HANDS_OFF)]
        return phases

    def _tangents(self, kf: Keyframe) -> FloatArray:
        """(2, 3) world directions of the hands' palm tangents in ``kf``, made perpendicular to the palms' normals."""
        _, R = self._hands_fk(kf.pelvis_position, kf.pelvis_quaternion, kf.joint_positions)
        out = []
        for h, body in enumerate((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY)):
            t = R[h] @ PALM_TANGENT
            n = R[h] @ PALM_NORMAL[body]
            t = t - (t @ n) * n
            out.append(t / np.linalg.norm(t))
        return np.array(out)

    def _palms(self, kf: Keyframe) -> tuple[FloatArray, FloatArray]:
        p, R = self._hands_fk(kf.pelvis_position, kf.pelvis_quaternion, kf.joint_positions)
        return p[0] + R[0] @ g1.HAND_PALM_POINT[g1.LEFT_HAND_BODY], p[1] + R[1] @ g1.HAND_PALM_POINT[g1.RIGHT_HAND_BODY]

    # ------------------------------------------------------------------------------------------
    # Foot skills: slide-box, kick-ball

    def _foot_keyframe(
        self,
        guess: Keyframe,
        pelvis_xy: FloatArray,
        yaw: float,
        right_foot: FloatArray,
        left_foot: FloatArray,
        *,
        skill: str,
        phase: str,
        object_pose: FloatArray,
    ) -> Keyframe:
        """A keyframe with both feet at given ankle positions (flat, heading ``yaw``), upper body kept."""
        quat = quat_multiply(yaw_quaternion(yaw), _pitch_only(guess.pelvis_quaternion))
        pelvis = np.array([*pelvis_xy, guess.pelvis_position[2]])
        R = yaw_rotation(yaw)
        q = guess.joint_positions.copy()
        for side, target in (("left", left_foot), ("right", right_foot)):
            sol = solve_leg(side, pelvis, quat, target, R, q)
            if sol.position_error_m > 0.005 or sol.rotation_error_rad > 0.02:
                raise PlanningError(
                    f"{skill}: phase {phase}: the {side} foot misses its target by {sol.position_error_m * 100:.1f} cm"
                )
            q = sol.q
        return Keyframe(pelvis, quat, q, object_pose[None])

    def _slide(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        skill = goal.skill
        target = np.asarray(goal.position[:2], dtype=float)
        left0, _ = self._feet(start)
        ankle_z = float(left0[2])
        anchor = slide_anchor(obj, target, foot_height=ankle_z)
        yaw = anchor.yaw
        object_pose = start.object_poses[0]
        phases = self._approach(start, obj, Stance(anchor.stance, yaw))
        current = phases[-1].end if phases else start
        left, _ = self._feet(current)
        u = anchor.direction
        side = np.array([-u[1], u[0]])
        distance = float(u @ (target - obj.position[:2]))
        if distance < 0.05:
            raise PlanningError(f"{skill}: the target is not ahead of the box along a slide direction")
        # Put the right toe on the box face, then push it in steps: right foot slides, left foot follows.
        contact = anchor.contact_point.copy()
        pelvis_xy = (left[:2] + contact[:2]) / 2
        kf = self._foot_keyframe(current, pelvis_xy, yaw, contact, left, skill=skill, phase="slide", object_pose=object_pose)
        phases.append(Phase("slide", kf, (False, False, True, True)))
        steps = max(1, math.ceil(distance / 0.15))
        step = distance / steps
        box = object_pose.copy()
        for _ in range(steps):
            contact = contact + np.array([*(u * step), 0.0])
            box = box.copy()
            box[:2] += u * step
            pelvis_xy = (left[:2] + contact[:2]) / 2
            kf = self._foot_keyframe(kf, pelvis_xy, yaw, contact, left, skill=skill, phase="slide", object_pose=box)
            phases.append(Phase("slide", kf, (False, False, True, True), duration_s=0.5))
            left = np.array([*(contact[:2] + side * self.config.step_limits.stance_width - u * 0.12), ankle_z])
            pelvis_xy = (left[:2] + contact[:2]) / 2
            kf = self._foot_keyframe(kf, pelvis_xy, yaw, contact, left, skill=skill, phase="slide", object_pose=box)
            phases.append(Phase("slide", kf, (False, False, True, True), duration_s=0.4))
        return phases

    def _kick(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        skill = goal.skill
        target = np.asarray(goal.position[:2], dtype=float)
        left0, _ = self._feet(start)
        ankle_z = float(left0[2])
        anchor = kick_anchor(obj, target, foot_height=ankle_z + 0.02)
        yaw = anchor.yaw
        u = anchor.direction
        object_pose = start.object_poses[0]
        phases = self._approach(start, obj, Stance(anchor.stance, yaw))
        current = phases[-1].end if phases else start
        left, right = self._feet(current)
        pelvis_xy = current.pelvis_position[:2]
        back = right + np.array([*(-u * 0.12), 0.05])
        strike = anchor.contact_point
        through = strike + np.array([*(u * 0.12), 0.04])
        kfs = []
        guess = current
        for name, foot, flags, pose, dur in (
            ("strike", back, (False, False, True, False), object_pose, 0.3),
            ("strike", strike, (False, False, True, True), object_pose, 0.15),
            (
                "strike",
                through,
                (False, False, True, False),
                _pose(np.array([*(obj.position[:2] + u * 0.3), obj.position[2]]), _yaw_of_quat(object_pose[3:])),
                0.1,
            ),
            (
                "recover",
                right,
                (False, False, True, True),
                _pose(np.array([*target, obj.position[2]]), _yaw_of_quat(object_pose[3:])),
                0.4,
            ),
        ):
            kf = self._foot_keyframe(guess, pelvis_xy, yaw, foot, left, skill=skill, phase=name, object_pose=pose)
            kfs.append(Phase(name, kf, flags, duration_s=dur))
            guess = kf
        return phases + kfs


def _snap(x: FloatArray) -> FloatArray:
    """Round to 1e-12 (and turn -0.0 into 0.0)."""
    return np.asarray(np.round(np.asarray(x, dtype=np.float64), 12) + 0.0, dtype=np.float64)


def _canonical(q: FloatArray) -> FloatArray:
    """Quaternions (..., 4) with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


def _pitch_only(q: FloatArray) -> FloatArray:
    """The pelvis quaternion with its yaw removed."""
    yaw = _yaw_of_quat(q)
    return quat_multiply(yaw_quaternion(-yaw), q)


__all__: Sequence[str] = (
    "CfGen",
    "CfGenConfig",
    "Goal",
    "SKILLS",
    "TEMPLATES",
    "object_states_from_scene",
    "robot_state_from_scene",
)
