"""CF-Gen: the rule-based planner that turns an object-level goal into a `Reference`.

`CfGen.plan(robot, objects, goal)` instantiates the goal's meta-skill template (`SKILLS`) in the
current scene: contact anchors from the object's geometry (`anchors`), keyframes from Drake IK
(`ik`), footsteps for every walk (`locomotion`), interpolated and timed into one reference
(`reference.build_reference`). `replan` does the same from any state mid-skill: a carried
object keeps being carried; a dropped or displaced one is walked back to and grasped again.

Phase templates (the paper's appendix), each phase with its contact flags (hands / feet):

- carry-box, relocate-ball: approach, crouch_grasp, lift (hands on), transport (hands on),
  crouch_place (hands on), recover.
- push-suitcase: approach (to 0.4 m behind the push face), crouch_contact (hands on), push (hands
  on, straight along the face's normal), recover; twice, from adjacent faces, when the goal lies more
  than 10 degrees off every face's normal (`anchors.push_legs`).
- slide-box: approach (to 0.2 m behind), slide (right foot on the box).
- kick-ball: approach, strike (right foot on the ball for the contact frames), recover.

A walk whose path is blocked by the object itself first goes to a waypoint beside it (phase
``waypoint``).

This module is the facade; the work is cut by responsibility into helper objects and functions
that `CfGen` owns and calls (composition, no mixins):

- `oc_drake.planning.goals` (pure): `Goal`, the skill tables, `CfGenConfig`, the scene's initial states.
- `oc_drake.planning.supports` (pure): support heights, the prop under an object, standing clear of
  it, targets inside static props.
- `oc_drake.planning.keyframes`: `KeyframeBuilder`, the IK keyframes (hands, crouch restarts,
  standing, release, feet); it owns the Drake `KeyframeSolver`.
- `oc_drake.planning.skills`: `SkillPhases`, the five templates' phases built from those keyframes.

`CfGen` itself checks the goal, moves the problem into the robot's local frame and back, and times
the phases into a reference.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.models.scene import Pose, SceneSpec
from oc_drake.planning.anchors import ObjectGeometry
from oc_drake.planning.goals import (
    SKILLS,
    TEMPLATES,
    CfGenConfig,
    Goal,
    object_states_from_scene,
    robot_state_from_scene,
)
from oc_drake.planning.keyframes import KeyframeBuilder
from oc_drake.planning.locomotion import MAX_WALK_DISTANCE_M
from oc_drake.planning.routes import object_footprint
from oc_drake.planning.skills import SkillPhases, predict_roll
from oc_drake.planning.supports import check_target_free, support_height
from oc_drake.reference import Keyframe, Reference, build_reference, hold_reference, transform_reference
from oc_drake.spatial import quat_multiply, wrap_angle, yaw_of_quat, yaw_quaternion
from oc_drake.state import ObjectStates, RobotState

FloatArray = NDArray[np.float64]
LocalPlanner = Callable[[RobotState, ObjectStates, Goal], Reference]
"""A plan computed in the robot's local frame: (robot, objects, goal) there to the reference there."""


class CfGen:
    """The planner for one scene (its static props are obstacles and supports).

    Args:
        scene: the scene (object kinds, sizes and the static props).
        config: the planner switches and limits.
        warm: solve the canned crouch postures (the IK restarts) now, about 40 ms, rather than
            during the first plan that needs them.

    Attributes:
        keyframes: the IK keyframes the phases are built from.
        skills: the templates' phases.
        ik: the Drake keyframe IK (``keyframes.ik``; its ``stats`` count the solves).
    """

    def __init__(self, scene: SceneSpec, config: CfGenConfig | None = None, *, warm: bool = True) -> None:
        self.scene = scene
        self.config = config or CfGenConfig()
        self.keyframes = KeyframeBuilder(self.config, warm=warm)
        self.skills = SkillPhases(scene, self.config, self.keyframes)
        self.ik = self.keyframes.ik

    # ------------------------------------------------------------------------------------------
    # Public API

    def plan(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int = 0) -> Reference:
        """A reference that executes ``goal`` from the robot and objects as they are now.

        The planning itself runs in the frame of the robot's pelvis (its x, y and yaw), and the
        result is moved back to the world: the same scene moved rigidly about z plans the same
        motion, so its contact flow (in the torso-yaw frame) is the same.

        Raises:
            PlanningError: the goal is malformed or unreachable, or the robot is farther from the
                object, or the object from the goal, than `MAX_WALK_DISTANCE_M` (checked up front).
        """
        self._check_goal(goal, objects)
        self._check_distances(robot, objects, goal)
        goal = replace(goal, support_top=self.support_height(goal, objects))
        return self._in_local_frame(robot, objects, goal, lambda r, o, g: self._plan_local(r, o, g, stage=stage))

    def replan(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int = 0) -> Reference:
        """A new plan from any state mid-skill.

        A box being put down near its target, the hands still on it (`SkillPhases.placing`), is
        put down again so that it lands on the target (`SkillPhases.replace_held`; a
        `PlanningError` when that is out of the hands' reach: the replanner then lets it go); a carried
        object (held between the hands, off its support) is carried on to the goal; anything else
        (dropped, displaced, not yet reached) is planned from the start of the template, from
        where the robot stands now.
        """
        obj = self._check_goal(goal, objects)
        self._check_distances(robot, objects, goal)
        goal = replace(goal, support_top=self.support_height(goal, objects))
        if self.skills.placing(robot, obj, goal):

            def place_again(r: RobotState, o: ObjectStates, g: Goal) -> Reference:
                start = Keyframe(
                    r.base_position.copy(), r.base_quaternion.copy(), r.joint_positions.copy(), o.pose(g.object)[None].copy()
                )
                phases = self.skills.replace_held(start, self._geometry(g, o), g)
                return build_reference(start, phases, limits=self.config.limits, object_names=(g.object,), stage=stage)

            return self._in_local_frame(robot, objects, goal, place_again)
        if goal.skill in ("carry-box", "relocate-ball") and self.skills.holding(robot, obj):

            def carry_on(r: RobotState, o: ObjectStates, g: Goal) -> Reference:
                start = Keyframe(
                    r.base_position.copy(), r.base_quaternion.copy(), r.joint_positions.copy(), o.pose(g.object)[None].copy()
                )
                phases = self.skills.carry_from_held(start, self._geometry(g, o), g)
                return build_reference(start, phases, limits=self.config.limits, object_names=(g.object,), stage=stage)

            return self._in_local_frame(robot, objects, goal, carry_on)
        return self.plan(robot, objects, goal, stage=stage)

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
        phases = self.skills.let_go(start, object_name)
        phases += self.keyframes.standing_phases(phases[-1].end if phases else start)
        if not phases:
            return hold_reference(start, 1, object_names=(object_name,))
        return build_reference(start, phases, limits=self.config.limits, object_names=(object_name,), stage=stage)

    def support_height(self, goal: Goal, objects: ObjectStates | None = None) -> float:
        """Top of the goal's support (0 for the floor), m; a movable support is read from ``objects``."""
        return support_height(self.scene, goal, objects)

    # ------------------------------------------------------------------------------------------
    # The plan in the robot's frame

    def _in_local_frame(self, robot: RobotState, objects: ObjectStates, goal: Goal, fn: LocalPlanner) -> Reference:
        yaw = float(yaw_of_quat(robot.base_quaternion))
        origin = np.array([robot.base_position[0], robot.base_position[1], 0.0])
        c, s = np.cos(-yaw), np.sin(-yaw)
        Rl = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        ql = yaw_quaternion(-yaw)
        # Inputs in the local frame are rounded to 1e-12: a scene moved about z then poses a
        # bit-identical problem (SNOPT stopped at its iteration limit is sensitive to the last bit).

        def to_local(position: FloatArray, quaternion: FloatArray) -> tuple[FloatArray, FloatArray]:
            """(..., 3) positions and (..., 4) quaternions, world to the local frame, rounded."""
            p = _snap((np.asarray(position, dtype=float) - origin) @ Rl.T)
            return p, _snap(_canonical(quat_multiply(ql, np.asarray(quaternion, dtype=float))))

        base_p, base_q = to_local(robot.base_position, robot.base_quaternion)
        local_robot = RobotState(
            base_p,
            base_q,
            robot.base_linear_velocity @ Rl.T,
            robot.base_angular_velocity @ Rl.T,
            robot.joint_positions,
            robot.joint_velocities,
        )
        poses = objects.poses.copy()
        poses[:, :3], poses[:, 3:] = to_local(poses[:, :3], poses[:, 3:])
        local_objects = ObjectStates(objects.names, poses, objects.velocities)
        local_goal = replace(
            goal,
            position=_snap((np.asarray(goal.position[:2], dtype=float) - origin[:2]) @ Rl[:2, :2].T),
            yaw=None if goal.yaw is None else float(_snap(wrap_angle(goal.yaw - yaw))),
        )
        # The static props in the same frame: the skills' support and routing geometry reads them.
        props = []
        for o in self.scene.objects:
            if not o.movable:
                p, q = to_local(np.array(o.pose.position), np.array(o.pose.quaternion))
                o = replace(
                    o, pose=Pose((float(p[0]), float(p[1]), float(p[2])), (float(q[0]), float(q[1]), float(q[2]), float(q[3])))
                )
            props.append(o)
        # The other movable objects, where they are now: the walks go around them.
        obstacles = [
            object_footprint(local_objects.poses[i], np.array(self.scene.object(name).half_extents))
            for i, name in enumerate(local_objects.names)
            if name != goal.object
        ]
        world_skills = self.skills
        self.skills = SkillPhases(replace(self.scene, objects=tuple(props)), self.config, self.keyframes, obstacles)
        try:
            local = fn(local_robot, local_objects, local_goal)
        finally:
            self.skills = world_skills
        return transform_reference(local, yaw, origin)

    def _plan_local(self, robot: RobotState, objects: ObjectStates, goal: Goal, *, stage: int) -> Reference:
        obj = self._geometry(goal, objects)
        start = Keyframe(
            robot.base_position.copy(),
            robot.base_quaternion.copy(),
            robot.joint_positions.copy(),
            objects.pose(goal.object)[None].copy(),
        )
        phases = self.keyframes.standing_phases(start)
        current = phases[-1].end if phases else start
        if goal.skill in ("carry-box", "relocate-ball"):
            phases += self.skills.carry(current, obj, goal)
        elif goal.skill == "push-suitcase":
            phases += self.skills.push(current, obj, goal)
        elif goal.skill == "slide-box":
            phases += self.skills.slide(current, obj, goal)
        else:
            phases += self.skills.kick(current, obj, goal)
        reference = build_reference(start, phases, limits=self.config.limits, object_names=(goal.object,), stage=stage)
        if goal.skill == "kick-ball":
            reference = predict_roll(reference, 0, np.asarray(goal.position[:2], dtype=float))
        return reference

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
        check_target_free(self.scene, goal, obj)
        return obj

    def _check_distances(self, robot: RobotState, objects: ObjectStates, goal: Goal) -> None:
        """Refuse a walk to the object, or a move of it to the goal, longer than `MAX_WALK_DISTANCE_M`."""
        robot_xy = np.asarray(robot.base_position[:2], dtype=float)
        object_xy = np.asarray(objects.pose(goal.object)[:2], dtype=float)
        goal_xy = np.asarray(goal.position[:2], dtype=float)
        if not np.all(np.isfinite(robot_xy)):
            raise PlanningError(f"{goal.skill}: non-finite robot position")
        for what, a, b in (("the robot to the object", robot_xy, object_xy), ("the object to the goal", object_xy, goal_xy)):
            distance = float(np.linalg.norm(b - a))
            if distance > MAX_WALK_DISTANCE_M:
                raise PlanningError(
                    f"{goal.skill}: {distance:.4g} m from {what} is more than the {MAX_WALK_DISTANCE_M:g} m a plan may cover"
                )

    def _geometry(self, goal: Goal, objects: ObjectStates) -> ObjectGeometry:
        spec = self.scene.object(goal.object)
        return ObjectGeometry.from_pose(spec.kind, objects.pose(goal.object), np.array(spec.half_extents))


def _snap(x: FloatArray) -> FloatArray:
    """Round to 1e-12 (and turn -0.0 into 0.0)."""
    return np.asarray(np.round(np.asarray(x, dtype=np.float64), 12) + 0.0, dtype=np.float64)


def _canonical(q: FloatArray) -> FloatArray:
    """Quaternions (..., 4) with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


__all__: Sequence[str] = (
    "CfGen",
    "CfGenConfig",
    "Goal",
    "SKILLS",
    "TEMPLATES",
    "object_states_from_scene",
    "robot_state_from_scene",
)
