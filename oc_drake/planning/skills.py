"""CF-Gen's five templates, phase by phase: the walks, the carry, the push, the slide and the kick.

`SkillPhases` turns a goal into the list of `Phase` keyframes of its template (see
`oc_drake.planning.goals.TEMPLATES`): contact anchors from the object's geometry (`anchors`),
two-handed, standing and foot keyframes from a shared `KeyframeBuilder` (`keyframes`), walks from
`locomotion`, and the support geometry from `supports`. `oc_drake.planning.cfgen.CfGen` calls it
in the robot's local frame and times the phases into a `Reference`.

- carry-box, relocate-ball: `carry` (approach, crouch_grasp, lift), then `transport_and_place`
  (transport, crouch_place, recover); `carry_from_held` carries on from a held object;
  `replace_held` puts a box held low over its support down again so that it lands on the target
  (`placing`, `landing.landing_pose`).
- push-suitcase: `push`; slide-box: `slide`; kick-ball: `kick`.
- `approach` walks to a stance, through a `waypoint` beside the object when it stands in the way;
  `let_go` backs the palms off an object before a stand-up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.models import g1
from oc_drake.models.objects import combined_friction
from oc_drake.models.scene import ObjectSpec, SceneSpec
from oc_drake.planning.anchors import (
    PRE_GRASP_CLEARANCE,
    SQUEEZE_DEPTH,
    HandAnchor,
    ObjectGeometry,
    grasp_anchors,
    half_depth,
    heading,
    hold_distance,
    kick_anchor,
    push_anchor,
    push_legs,
    slide_anchor,
)
from oc_drake.planning.goals import HANDS_OFF, HANDS_ON, CfGenConfig, Goal
from oc_drake.planning.keyframes import KeyframeBuilder
from oc_drake.planning.landing import box_corners, landing_pose
from oc_drake.planning.locomotion import Stance, walk_phases
from oc_drake.planning.routes import Footprint, prop_footprints, route
from oc_drake.planning.supports import SUPPORT_CLEARANCE, clear_of_support, exit_distance, support_height, support_under
from oc_drake.reference import Keyframe, Phase, Reference, time_phase
from oc_drake.rolling import GRAVITY, ROLLING_RESISTANCE
from oc_drake.spatial import rotation_to_quat, wrap_angle, yaw_of_quat, yaw_quaternion, yaw_rotation
from oc_drake.state import RobotState

FloatArray = NDArray[np.float64]

KICK_FOOT_LIFT = 0.08
"""The kicking ankle's height above its standing height through the swing, m."""
KICK_BACK_SWING = 0.12
"""How far behind its stance the kicking foot swings back, m."""
KICK_FOLLOW_THROUGH = 0.15
"""How far past the contact the kicking foot swings through, m."""
KICK_THROUGH_HOLD_S = 0.25
"""The kicking foot holds its follow-through this long before it comes down, s."""
KICK_DECELERATION = 5.0 * ROLLING_RESISTANCE * GRAVITY / 7.0
"""A rolling ball's deceleration under the floor's rolling resistance, m/s^2 (`oc_drake.rolling`)."""
KICK_SPEED_GAIN = 2.5
"""The kicked ball's speed over the foot's planned mean speed through the swing, as the plan assumes.

Chosen so that kicks fall short rather than long. Measured in the assisted loop: with 1.2 a kick
planned for under 1 m rolled 1.1 to 2.3 m (the foot cannot swing slowly enough to be gentle at
that gain); with 2.5, on seeds 100 to 119 (65 kicks), a kick rolled 0.42 to 0.52 of its planned
distance on average in every distance band (0.1 to 0.72 of it), so each covers about half of what
is left and a goal 2 to 4 m away takes about 3 kicks (the ball's speed saturates near 1.5 m/s: the
joint servo does not swing the foot faster than about 1 m/s).
"""
KICK_MIN_SWING_S = 0.2
"""The swing through the ball takes at least this long, s."""
KICK_MAX_SWING_S = 1.5
"""... and at most this long, s."""
CARRY_PALM_HEIGHT = 0.85
"""Palm height while carrying, m."""
SLIDE_STROKE = 0.15
"""The longest push of one slide stroke (the right foot, lifted), m."""
SLIDE_PELVIS_FALLBACKS = (0.0, 0.25, 0.5)
"""A slide keyframe's pelvis over the loaded foot, else these fractions of the way to the feet's midpoint."""
SLIDE_PELVIS_DROP = 0.045
"""How much lower the pelvis stands while sliding, m: at standing height the right leg, over the left foot, fell 1 to 2 cm short of the box; 6 cm lower the left foot could not swing behind."""
SLIDE_FOOT_LIFT = 0.04
"""How far the pushing foot's sole stays above the floor during a stroke, m (its toe still on the box's face).

At 0.02 m the foot, on the robot standing on its left leg, sagged 1 to 2 cm in physics: the sole
dragged on the floor, the toe pushed at the face's bottom edge, and a stroke moved the box 2 to 3 cm
of its 0.15 m (slide-box seed 204)."""
SLIDE_SWING_LIFT = 0.04
"""The apex of a slide's foot swings (the right toe onto the face, the left foot stepping up), m."""
LIFT_CLEARANCE = 0.10
"""Minimum rise of a lifted object above where it was, m."""
HANDS_AT_OBJECT = 0.1
"""The hands' midpoint within this much (m) beyond an object's largest half extent from its centre: the hands are at it."""
MAX_GRASP_HEIGHT = 1.25
"""Highest palm target the G1 can reach, m; above it a plan is refused before any IK."""
RAISED_SUPPORT_CLEARANCE = 0.25
"""Where the hands hang under a support's top, the grasp stance stands this far outside its footprint, m
(`SkillPhases.carry`): far enough that the hands, hanging up to 0.2 m ahead of the pelvis, stay outside it."""
RAISE_MARGIN_M = 0.03
"""The raised hands clear a support's top and its near edge by this much, m (`SkillPhases.carry`)."""
STANCE_PROP_MARGIN_M = SUPPORT_CLEARANCE - 0.01
"""A grasp stance closer than this to a static prop's footprint is blocked (`SkillPhases.grasp_anchor`), m.

Just under `SUPPORT_CLEARANCE`, so the stance in front of the table an object stands on is not blocked."""
PALM_OBSTACLE_MARGIN_M = g1.HAND_SPHERE_RADIUS + 0.02
"""A grasp whose palm point (closed or at the pre-grasp) comes closer than this to another movable object's footprint is blocked, m (`SkillPhases.grasp_anchor`)."""
PLACE_AGAIN_MAX_DISTANCE = 0.25
"""A box held low over its support is put down again (`SkillPhases.replace_held`) when it would land at most this far off its target, m."""
PLACE_AGAIN_CLEARANCE = 0.02
"""How high `SkillPhases.replace_held` raises a held box off its support before moving it, m (free of its friction)."""
PLACING_BELOW = 0.02
"""... with its lowest corner at most this far below the support's top (contact penetration), m."""
PLACING_HEIGHT = 0.10
"""A gripped box whose lowest corner is at most this high above its goal's support is being put down (`SkillPhases.placing`), m."""
DRAG_STEP = 0.04
"""`SkillPhases.replace_held` keyframes a move every this much, m (the palms stay within a few mm of their height).

The joints are interpolated between keyframes: over a single 10 cm one the palms arc by 2 cm."""
GRIP_SLACK = 0.03
"""The palms grip a box when they are at most this much farther apart than touching both faces, m."""


class SkillPhases:
    """The phases of each template, for one scene.

    Args:
        scene: the scene (its static props are supports and obstacles).
        config: the planner switches (face choice) and step limits.
        keyframes: the keyframe builder the phases' postures come from.
        obstacles: more footprints the walks go around (the movable objects a plan does not move,
            `routes.object_footprint`); the stances do not avoid them, and a grasp keeps its palms out of
            them where one of its approaches can (`grasp_anchor`).
    """

    def __init__(
        self, scene: SceneSpec, config: CfGenConfig, keyframes: KeyframeBuilder, obstacles: Sequence[Footprint] = ()
    ) -> None:
        self.scene = scene
        self.config = config
        self.keyframes = keyframes
        self._footprints = prop_footprints(scene)
        self._obstacles = list(obstacles)
        self._route_footprints = [*self._footprints, *self._obstacles]

    # ------------------------------------------------------------------------------------------
    # Walks

    def walk(
        self, start: Keyframe, stance: Stance, *, name: str, carried: bool = False, hands: tuple[bool, bool] = (False, False)
    ) -> list[Phase]:
        """Footsteps from ``start`` to ``stance`` (one phase per step keyframe), the object carried or not.

        The walk goes around the static props and the ``obstacles`` (the other movable objects;
        `routes.route`): through each waypoint, facing the next, then to ``stance``.
        """
        feet = self.keyframes.feet(start)
        p0 = (feet[0][:2] + feet[1][:2]) / 2
        points = route(p0, np.asarray(stance.position, dtype=float), self._route_footprints)
        # Each waypoint faces the next (the last one, the stance).
        stances = [Stance(w, heading(nxt - w)) for w, nxt in zip(points, [*points[1:], stance.position], strict=False)]
        phases: list[Phase] = []
        current = start
        for target in [*stances, stance]:
            phases += walk_phases(
                current,
                self.keyframes.feet(current),
                target,
                limits=self.config.step_limits,
                carried=(carried,),
                hand_contacts=hands,
                name=name,
            )
            current = phases[-1].end if phases else current
        return phases

    def approach(self, start: Keyframe, obj: ObjectGeometry, stance: Stance, *, name: str = "approach") -> list[Phase]:
        """Walk to ``stance``, around the object through a waypoint when it lies on the straight path."""
        p0 = (self.keyframes.feet(start)[0][:2] + self.keyframes.feet(start)[1][:2]) / 2
        waypoint = self.waypoint(p0, stance.position, obj)
        phases: list[Phase] = []
        current = start
        if waypoint is not None:
            direction = stance.position - waypoint
            phases += self.walk(current, Stance(waypoint, heading(direction)), name="waypoint")
            current = phases[-1].end if phases else current
        phases += self.walk(current, stance, name=name)
        return phases

    @staticmethod
    def waypoint(start: FloatArray, goal: FloatArray, obj: ObjectGeometry) -> FloatArray | None:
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

    def grasp_anchor(self, obj: ObjectGeometry, robot_xy: FloatArray, skill: str) -> HandAnchor:
        """The grasp's anchor: faces chosen from the approach direction (or, without face choice, the -x side).

        The stance stands `SUPPORT_CLEARANCE` outside a table or shelf under the object, and the first
        approach whose stance is not in a static prop's footprint (grown by `STANCE_PROP_MARGIN_M`) wins: a
        box fallen beside a table is grasped from the side away from it. When every stance is blocked, the
        best approach is kept and the approach walk or the keyframes will say what fails.
        """
        if not self.config.face_choice:
            # Ablation: always approach along the object's +x axis (stand on its -x side).
            robot_xy = obj.position[:2] - obj.axis(0) * 2.0
        support = support_under(self.scene, obj)
        candidates = [
            replace(a, stance=clear_of_support(a.stance, a.approach, obj.position, support))
            for a in grasp_anchors(obj, robot_xy, skill=skill)
        ]
        clear = [a for a in candidates if not any(f.contains(a.stance, STANCE_PROP_MARGIN_M) for f in self._footprints)]
        for anchor in clear:
            if self._palms_clear(anchor):
                return anchor
        return clear[0] if clear else candidates[0]

    def _palms_clear(self, anchor: HandAnchor) -> bool:
        """Whether the palms, closed and at the pre-grasp, stay `PALM_OBSTACLE_MARGIN_M` out of every obstacle's footprint.

        On stack-boxes seed 1 #0 a box knocked off the stack lay 0.35 m from the one to be grasped,
        the left palm's pre-grasp inside it: the hand struck it at every try, a monitor replan every
        8 s, until the stall give-up.
        """
        pre = anchor.offset(PRE_GRASP_CLEARANCE)
        palms = (anchor.left_palm, anchor.right_palm, pre.left_palm, pre.right_palm)
        return not any(f.contains(p[:2], PALM_OBSTACLE_MARGIN_M) for f in self._obstacles for p in palms)

    def carry(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """carry-box, relocate-ball: approach, crouch_grasp, lift, then `transport_and_place`."""
        skill = goal.skill
        robot_xy = start.pelvis_position[:2]
        anchor = self.grasp_anchor(obj, robot_xy, skill)
        if anchor.left_palm[2] > MAX_GRASP_HEIGHT:
            raise PlanningError(
                f"{skill}: phase crouch_grasp: the grasp is {anchor.left_palm[2]:.2f} m high, above the {MAX_GRASP_HEIGHT} m the G1 reaches"
            )
        object_pose = start.object_poses[0]
        kf = self.keyframes
        support = support_under(self.scene, obj)
        # The walk keeps the pelvis height and tilt and the arms of ``start``: its hands hang as high at the stance.
        if support is not None and self._hands_under(start, support):
            # The hands hang under the support's top at the stance: stand further back, raise them clear of
            # the top, then reach over it. Where that reach fails, the grasp as it was.
            back = replace(
                anchor,
                stance=clear_of_support(
                    anchor.stance, anchor.approach, obj.position, support, clearance=RAISED_SUPPORT_CLEARANCE
                ),
            )
            try:
                raised_phases = self.approach(start, obj, Stance(back.stance, back.yaw))
                raised_current = raised_phases[-1].end if raised_phases else start
                lifted = kf.hands_keyframe(
                    raised_current, back.yaw, self._hands_raised(back, obj, support), skill=skill,
                    phase="crouch_grasp", object_pose=object_pose, balanced=True,
                )  # fmt: skip
                raised_phases.append(Phase("crouch_grasp", lifted, HANDS_OFF))
                return raised_phases + self._grasp_and_carry(lifted, obj, goal, back, object_pose)
            except PlanningError:
                pass
        phases = self.approach(start, obj, Stance(anchor.stance, anchor.yaw))
        current = phases[-1].end if phases else start
        return phases + self._grasp_and_carry(current, obj, goal, anchor, object_pose)

    def _hands_under(self, kf: Keyframe, support: ObjectSpec) -> bool:
        """Whether a hand of ``kf`` hangs lower than `RAISE_MARGIN_M` above ``support``'s top (its sphere's bottom).

        Then the hands, moving up and forward to the pre-grasp together, would meet the support's edge
        from below (seen: carry-box seed 9393 episode 4, a 0.67 m table).
        """
        top = float(support.pose.position[2] + support.half_extents[2])
        return any(float(p[2]) - g1.HAND_SPHERE_RADIUS < top + RAISE_MARGIN_M for p in self.keyframes.palms(kf))

    def _hands_raised(self, anchor: HandAnchor, obj: ObjectGeometry, support: ObjectSpec) -> HandAnchor:
        """The pre-grasp palms pulled back over the support's near edge and `RAISE_MARGIN_M` higher."""
        pre = anchor.offset(PRE_GRASP_CLEARANCE)
        mid = (pre.left_palm + pre.right_palm) / 2
        back = exit_distance(anchor.approach, mid, support) + g1.HAND_SPHERE_RADIUS + RAISE_MARGIN_M
        shift = np.array([*(-anchor.approach * back), RAISE_MARGIN_M])
        return replace(pre, left_palm=pre.left_palm + shift, right_palm=pre.right_palm + shift, tangents=None)

    def _grasp_and_carry(
        self, current: Keyframe, obj: ObjectGeometry, goal: Goal, anchor: HandAnchor, object_pose: FloatArray
    ) -> list[Phase]:
        """From standing at ``anchor``'s stance: crouch_grasp, lift, then `transport_and_place`."""
        skill = goal.skill
        kf = self.keyframes
        stance_xy, yaw = anchor.stance, anchor.yaw
        phases: list[Phase] = []
        pre = kf.hands_keyframe(
            current,
            yaw,
            anchor.offset(PRE_GRASP_CLEARANCE),
            skill=skill,
            phase="crouch_grasp",
            object_pose=object_pose,
            balanced=True,
        )
        grasp = kf.hands_keyframe(pre, yaw, anchor, skill=skill, phase="crouch_grasp", object_pose=object_pose, balanced=True)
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
            None if obj.kind == "ball" else kf.tangents(grasp),
        )
        lifted_pose = np.concatenate([object_pose[:3] + shift, object_pose[3:]])
        lift = kf.hands_keyframe(
            grasp, yaw, lift_anchor, skill=skill, phase="lift", object_pose=lifted_pose, upright=True, balanced=True
        )
        phases.append(Phase("lift", lift, HANDS_ON))
        phases += self.transport_and_place(lift, obj, goal, lift_anchor, rel, crouch=grasp)
        return phases

    def transport_and_place(
        self, lift: Keyframe, obj: ObjectGeometry, goal: Goal, held: HandAnchor, rel: FloatArray, crouch: Keyframe | None = None
    ) -> list[Phase]:
        """From holding the object (palms at ``held``), walk to the goal, put it down, let go, stand.

        ``rel`` is the (3,) object centre relative to the palms' midpoint, m; ``crouch`` (the grasp
        keyframe, when known) is a second initial guess for the place keyframe.
        """
        skill = goal.skill
        yaw0 = held.yaw
        object_pose = lift.object_poses[0]
        obj_yaw = float(yaw_of_quat(object_pose[3:]))
        turn = 0.0 if goal.yaw is None else float(wrap_angle(goal.yaw - obj_yaw))
        target_xy = np.asarray(goal.position[:2], dtype=float)
        if goal.yaw is None:
            direction = target_xy - lift.pelvis_position[:2]
            if np.linalg.norm(direction) > 0.3:
                turn = float(wrap_angle(heading(direction) - yaw0))
        yaw = yaw0 + turn
        approach = np.array([np.cos(yaw), np.sin(yaw)])
        R = yaw_rotation(turn)
        # The palms relative to the object, rotated with it.
        mid = (held.left_palm + held.right_palm) / 2
        support = support_height(self.scene, goal)  # resolved into goal.support_top by CfGen.plan
        centre = np.array([*target_xy, support + obj.height / 2])
        place_mid = centre - R @ rel
        if place_mid[2] < 0.08:
            raise PlanningError(f"{skill}: phase crouch_place: the palms would be {place_mid[2]:.2f} m high")
        left = place_mid + R @ (held.left_palm - mid)
        right = place_mid + R @ (held.right_palm - mid)
        stance_xy = place_mid[:2] - approach * hold_distance(float(place_mid[2]), half_depth(obj, held.approach))
        support_spec = self.scene.object(goal.support) if goal.support is not None else None
        if support_spec is not None and not support_spec.movable:
            stance_xy = clear_of_support(stance_xy, approach, place_mid, support_spec)
        tangents = None if held.tangents is None else held.tangents @ R.T
        place_anchor = HandAnchor(
            approach, stance_xy, left, right, R @ held.left_normal, R @ held.right_normal, held.face_axis, tangents
        )
        # Transport: walk (object carried rigidly) to the place stance.
        phases = self.walk(lift, Stance(stance_xy, yaw), name="transport", carried=True, hands=(True, True))
        current = phases[-1].end if phases else lift
        placed_pose = _pose(centre, float(yaw_of_quat(object_pose[3:])) + turn)
        alternatives = [crouch] if crouch is not None else []
        kf = self.keyframes
        place = kf.hands_keyframe(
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
        release = kf.release_keyframe(place, yaw, place_anchor, skill=skill, object_pose=placed_pose)
        stand = kf.stand_keyframe(release, skill=skill, phase="recover", object_pose=placed_pose)
        phases += [Phase("recover", release, HANDS_OFF), Phase("recover", stand, HANDS_OFF)]
        return phases

    def placing(self, robot: RobotState, obj: ObjectGeometry, goal: Goal) -> bool:
        """Whether the hands grip a carry-box goal's box low over its support, within `PLACE_AGAIN_MAX_DISTANCE` of landing on the target.

        Low: its lowest corner at most `PLACING_HEIGHT` above the support (a box hung tilted and
        put down stands on an edge); it lands where `landing.landing_pose` says, were it let go
        now. This is the state `replace_held` plans from: a place about to be let go.
        """
        if goal.skill != "carry-box" or obj.kind != "box" or not self.gripping(robot, obj):
            return False
        pose = np.concatenate([obj.position, rotation_to_quat(obj.rotation)])
        support = support_height(self.scene, goal)
        if not -PLACING_BELOW <= float(box_corners(pose, obj.half_extents)[:, 2].min()) - support <= PLACING_HEIGHT:
            return False
        landed = landing_pose(pose, obj.half_extents, support)
        return float(np.linalg.norm(np.asarray(goal.position[:2], dtype=float) - landed[:2])) <= PLACE_AGAIN_MAX_DISTANCE

    def gripping(self, robot: RobotState, obj: ObjectGeometry) -> bool:
        """Whether the palms stand at the object's faces, one on each side (touching them, or pressed in)."""
        p, R = self.keyframes.hands_fk(robot.base_position, robot.base_quaternion, robot.joint_positions)
        palms = g1.palm_points(p, R)
        local = np.array([obj.rotation.T @ (palm - obj.position) for palm in palms])  # (2, 3) in the box frame
        axis = int(np.argmax(np.abs(local[0, :2] - local[1, :2])))  # the box axis across the palms
        span = abs(float(local[0, axis] - local[1, axis]))
        width = 2.0 * float(obj.half_extents[axis])
        inside = np.all(np.abs(local[:, 1 - axis]) <= obj.half_extents[1 - axis]) and np.all(
            np.abs(local[:, 2]) <= obj.half_extents[2]
        )
        return bool(inside) and width < span <= width + 2.0 * g1.HAND_SPHERE_RADIUS + GRIP_SLACK

    def replace_held(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """carry-box from a `placing` state, the hands alone: lift, transport, crouch_place, recover, so that the box lands on the target.

        Where it would land were it let go now is `landing.landing_pose`; the box is moved by the
        target minus that. Held the same way (the palms still squeezing, aimed `SQUEEZE_DEPTH` into
        the faces, as `carry_from_held`), it hangs as it hung and lands moved by as much. The palms
        raise it `PLACE_AGAIN_CLEARANCE`, move it over (a keyframe every `DRAG_STEP`) with the feet
        where they are, and lower it until its lowest corner touches the support again. When the
        whole move is out of the hands' reach, half of it (the replanner judges the landing again
        before letting go).

        Raises:
            PlanningError: not even half the move is within reach.
        """
        kf = self.keyframes
        yaw = float(yaw_of_quat(start.pelvis_quaternion))
        at = kf.anchor_at_palms(start, yaw, kf.tangents(start))
        n = at.right_normal
        held = replace(at, left_palm=at.left_palm - SQUEEZE_DEPTH * n, right_palm=at.right_palm + SQUEEZE_DEPTH * n)
        pose = start.object_poses[0]
        support = support_height(self.scene, goal)
        landed = landing_pose(pose, obj.half_extents, support)
        shift = np.asarray(goal.position[:2], dtype=float) - landed[:2]
        drop = support - float(box_corners(pose, obj.half_extents)[:, 2].min())
        error: PlanningError | None = None
        for fraction in (1.0, 0.5):
            try:
                return self._move_held(start, yaw, held, pose, fraction * shift, drop, landed, skill=goal.skill)
            except PlanningError as e:
                error = error or e
        assert error is not None
        raise error

    def _move_held(
        self, start: Keyframe, yaw: float, held: HandAnchor, pose: FloatArray, shift: FloatArray, drop: float,
        landed: FloatArray, *, skill: str,
    ) -> list[Phase]:  # fmt: skip
        """`replace_held`'s phases for a (2,) ``shift`` (m), the palms ending ``drop`` (m) above where they start."""
        kf = self.keyframes
        phases: list[Phase] = []
        guess = start
        hands = held
        steps = max(1, math.ceil(float(np.linalg.norm(shift)) / DRAG_STEP))
        moves = [("transport", np.array([*(shift * (i + 1) / steps), PLACE_AGAIN_CLEARANCE])) for i in range(steps)]
        for name, offset in (
            ("lift", np.array([0.0, 0.0, PLACE_AGAIN_CLEARANCE])),
            *moves,
            ("crouch_place", np.array([*shift, drop])),
        ):
            hands = replace(held, left_palm=held.left_palm + offset, right_palm=held.right_palm + offset)
            box = np.concatenate([pose[:3] + offset, pose[3:]])
            guess = kf.hands_keyframe(
                guess, yaw, hands, skill=skill, phase=name, object_pose=box, alternatives=[start], roll_optional=True,
                balanced=True,
            )  # fmt: skip
            phases.append(Phase(name, guess, HANDS_ON))
        placed = np.concatenate([landed[:2] + shift, landed[2:]])
        release = kf.release_keyframe(guess, yaw, hands, skill=skill, object_pose=placed)
        stand = kf.stand_keyframe(release, skill=skill, phase="recover", object_pose=placed)
        return [*phases, Phase("recover", release, HANDS_OFF), Phase("recover", stand, HANDS_OFF)]

    def holding(self, robot: RobotState, obj: ObjectGeometry) -> bool:
        """Whether the object sits between the hands, off the floor (what a replan carries on from)."""
        p, _ = self.keyframes.hands_fk(robot.base_position, robot.base_quaternion, robot.joint_positions)
        lifted = obj.bottom > 0.05
        return at_object(p.mean(axis=0), obj) and lifted

    def carry_from_held(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """A carry on from an object held between the palms: the squeeze re-aimed, then `transport_and_place`.

        The place is planned from the object as it hangs in the hands: a box so that it lands on the
        target (`landing_offset`), a ball with its centre there.
        """
        kf = self.keyframes
        yaw = float(yaw_of_quat(start.pelvis_quaternion))
        at = kf.anchor_at_palms(start, yaw, None if obj.kind == "ball" else kf.tangents(start))
        n = at.right_normal
        # The palms stand on the faces now (the object stops them); aim them SQUEEZE_DEPTH further in,
        # as the grasp did, or the replanned carry holds the object by feedforward alone.
        left, right = at.left_palm - SQUEEZE_DEPTH * n, at.right_palm + SQUEEZE_DEPTH * n
        held = replace(at, left_palm=left, right_palm=right)
        if obj.kind == "box":
            rel = self.landing_offset(start.object_poses[0], obj, goal, (left + right) / 2)
        else:
            rel = start.object_poses[0, :3] - (left + right) / 2
        try:
            regrip = kf.hands_keyframe(
                start, yaw, held, skill=goal.skill, phase="transport", object_pose=start.object_poses[0], upright=True,
                roll_optional=True, balanced=True,
            )  # fmt: skip
        except PlanningError:
            # The squeeze cannot be re-aimed from this posture: carry on as the hands are (the
            # executor's squeeze feedforward still presses), rather than not replanning at all.
            return self.transport_and_place(start, obj, goal, replace(held, left_palm=left + SQUEEZE_DEPTH * n,
                                            right_palm=right - SQUEEZE_DEPTH * n), rel)  # fmt: skip
        return [Phase("transport", regrip, HANDS_ON), *self.transport_and_place(regrip, obj, goal, held, rel)]

    def landing_offset(self, pose: FloatArray, obj: ObjectGeometry, goal: Goal, palms: FloatArray) -> FloatArray:
        """(3,) where a box held at ``pose`` lands, relative to the (3,) ``palms`` midpoint holding it, m: `transport_and_place`'s ``rel``.

        In x, y: its `landing.landing_pose` on the goal's support minus the palms'. In z: its centre
        at rest (half its height above the support) minus the palms' height when its lowest corner
        touches the support. Placed from it, the box is put down at that height, the palms over
        the target minus the x, y part, and lands on the target. A level box: its centre minus the palms.
        """
        support = support_height(self.scene, goal)
        landed = landing_pose(pose, obj.half_extents, support)
        lowest = float(box_corners(pose, obj.half_extents)[:, 2].min())
        return np.array([*(landed[:2] - palms[:2]), obj.height / 2 - (float(palms[2]) - lowest)])

    def let_go(self, start: Keyframe, object_name: str) -> list[Phase]:
        """A release before standing up when the palms are still at the object (none otherwise, or if out of reach).

        A task can complete while the hands still touch the object (a replan finds the box on its
        target mid-place); standing straight up from there drags the box along (seen in physics:
        the task undone by its own stand-up).
        """
        spec = self.scene.object(object_name)
        pose = start.object_poses[0]
        obj = ObjectGeometry.from_pose(spec.kind, pose, np.array(spec.half_extents))
        yaw = float(yaw_of_quat(start.pelvis_quaternion))
        at = self.keyframes.anchor_at_palms(start, yaw)
        if not at_object((at.left_palm + at.right_palm) / 2, obj):
            return []
        try:
            return [Phase("recover", self.keyframes.release_keyframe(start, yaw, at, skill="stand", object_pose=pose), HANDS_OFF)]
        except PlanningError:
            return []  # stand up as the hands are: a failed release is no reason not to stand

    # ------------------------------------------------------------------------------------------
    # push-suitcase

    def push(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """push-suitcase: one straight push, or two (`push_legs`), each approach, crouch_contact, push, recover.

        Every push moves the suitcase without turning it, the palms on a face and the robot facing
        along that face's normal. The goal within `PUSH_DIRECT_MAX_ANGLE` of the best face's normal
        is pushed to directly; otherwise the suitcase goes along that normal first, then from the
        adjacent face along its normal. An earlier template turned the robot and the suitcase about
        the pelvis, hands on, until the goal lay ahead (``align``): two palms on one face cannot do
        that in physics (the suitcase would have to slide sideways under them), so the suitcase
        stayed, the plan's did not, and the monitor replanned every try (push-suitcase seed 0:
        5 replans in 120 s, the suitcase never moved).
        """
        phases: list[Phase] = []
        current, geometry = start, obj
        spec = self.scene.object(goal.object)
        sliding = combined_friction(spec.mu, self.scene.floor.friction)
        for leg_target in push_legs(geometry, np.asarray(goal.position[:2], dtype=float)):
            leg = self._push_leg(current, geometry, leg_target, goal.skill, sliding)
            phases += leg
            current = leg[-1].end
            geometry = replace(geometry, position=np.asarray(current.object_poses[0, :3], dtype=float))
        return phases

    def _push_leg(self, start: Keyframe, obj: ObjectGeometry, target: FloatArray, skill: str, sliding: float) -> list[Phase]:
        """One straight push of ``obj`` to ``target`` (x, y) from the face `push_anchor` picks, then the release.

        ``sliding``: the friction coefficient between the object and the floor (for the palms' height).
        """
        kf = self.keyframes
        anchor = push_anchor(obj, target, skill=skill, sliding_friction=sliding)
        yaw = anchor.yaw
        move = target - obj.position[:2]
        if float(move @ anchor.direction) <= 0.0:
            raise PlanningError(f"{skill}: the goal is behind the push face; choose a goal beyond the suitcase")
        object_pose = start.object_poses[0]
        phases = self.approach(start, obj, Stance(anchor.pre_contact_stance, yaw))
        current = phases[-1].end if phases else start
        step_in = self.walk(current, Stance(anchor.contact_stance, yaw), name="crouch_contact")
        phases += step_in
        current = step_in[-1].end if step_in else current
        normal = np.array([*anchor.direction, 0.0])
        hands = HandAnchor(anchor.direction, anchor.contact_stance, anchor.left_palm, anchor.right_palm, normal, normal, -1)
        pre = kf.hands_keyframe(
            current,
            yaw,
            hands.offset(PRE_GRASP_CLEARANCE),
            skill=skill,
            phase="crouch_contact",
            object_pose=object_pose,
        )
        # Push walking upright when the hands allow it: a crouched, pitched pelvis leaves the legs little reach.
        try:
            contact = kf.hands_keyframe(
                pre, yaw, hands, skill=skill, phase="crouch_contact", object_pose=object_pose, upright=True
            )
        except PlanningError:
            contact = kf.hands_keyframe(pre, yaw, hands, skill=skill, phase="crouch_contact", object_pose=object_pose)
        phases += [Phase("crouch_contact", pre, HANDS_OFF), Phase("crouch_contact", contact, HANDS_ON)]
        current = contact
        pelvis = contact.pelvis_position[:2].copy()
        # The robot keeps its heading and moves with the suitcase: the stance shifts by the suitcase's move.
        push = self.walk(current, Stance(pelvis + move, yaw), name="push", carried=True, hands=(True, True))
        phases += push
        current = push[-1].end if push else current
        final_pose = current.object_poses[0]
        heading_vec = np.array([np.cos(yaw), np.sin(yaw)])
        release_anchor = HandAnchor(
            heading_vec,
            current.pelvis_position[:2],
            *kf.palms(current),
            np.array([*heading_vec, 0.0]),
            np.array([*heading_vec, 0.0]),
            -1,
        )
        release = kf.hands_keyframe(
            current,
            yaw,
            release_anchor.offset(0.08),
            skill=skill,
            phase="recover",
            object_pose=final_pose,
        )
        stand = kf.stand_keyframe(release, skill=skill, phase="recover", object_pose=final_pose)
        phases += [Phase("recover", release, HANDS_OFF), Phase("recover", stand, HANDS_OFF)]
        return phases

    # ------------------------------------------------------------------------------------------
    # Foot skills: slide-box, kick-ball

    def slide(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """slide-box: approach, then the right foot pushes the box on in strokes of at most `SLIDE_STROKE` m.

        Each stroke: the weight onto the left foot, the right foot lifted `SLIDE_FOOT_LIFT` off the
        floor (its toe still on the box's face), pushed on with the box, put down; the weight onto
        the right foot, and the left foot stepped up after it (lifted, its flag off). The pushing foot
        never bears on the floor while it moves: an earlier template dragged both feet along the
        floor under half the robot's weight each, which friction does not allow, and in physics the
        box never moved (slide-box seed 100: 1 cm in 90 s, a replan every 8 s).
        """
        skill = goal.skill
        kf_builder = self.keyframes
        target = np.asarray(goal.position[:2], dtype=float)
        left0, _ = kf_builder.feet(start)
        ankle_z = float(left0[2])
        anchor = slide_anchor(obj, target, foot_height=ankle_z)
        yaw = anchor.yaw
        object_pose = start.object_poses[0]
        phases = self.approach(start, obj, Stance(anchor.stance, yaw))
        current = phases[-1].end if phases else start
        left, right = kf_builder.feet(current)
        u = anchor.direction
        side = np.array([-u[1], u[0]])
        distance = float(u @ (target - obj.position[:2]))
        if distance < 0.05:
            raise PlanningError(f"{skill}: the target is not ahead of the box along a slide direction")
        both, left_only, right_only = (False, False, True, True), (False, False, True, False), (False, False, False, True)
        lift = np.array([0.0, 0.0, SLIDE_FOOT_LIFT])
        swing_lift = np.array([0.0, 0.0, SLIDE_SWING_LIFT])

        # Below the standing height, not below where the approach ended: a replan starts from where
        # physics put the pelvis, often a few cm low already, and lower still the left foot cannot swing behind.
        pelvis_z = g1.NOMINAL_PELVIS_HEIGHT["knees_bent"] - SLIDE_PELVIS_DROP

        def keyframe(
            guess: Keyframe,
            pelvis_xy: FloatArray,
            right_foot: FloatArray,
            left_foot: FloatArray,
            box: FloatArray,
            *,
            swing: bool = False,
        ) -> Keyframe:
            # A foot in the air need not be flat: the swing apexes, over the other foot, would tilt it up to 0.1 rad.
            low = replace(guess, pelvis_position=np.array([*guess.pelvis_position[:2], pelvis_z]))
            # The pelvis over the loaded foot; where the other foot is then out of reach (feet that
            # physics left farther apart than planned: seed 100 gave up after 20 such replans), a
            # part of the way back toward the feet's midpoint.
            middle = (np.asarray(right_foot[:2]) + np.asarray(left_foot[:2])) / 2
            error: PlanningError | None = None
            for shift in SLIDE_PELVIS_FALLBACKS:
                try:
                    return kf_builder.foot_keyframe(
                        low,
                        np.asarray(pelvis_xy) + shift * (middle - np.asarray(pelvis_xy)),
                        yaw,
                        right_foot,
                        left_foot,
                        skill=skill,
                        phase="slide",
                        object_pose=box,
                        tolerance=(0.005, 0.15 if swing else 0.02),
                    )
                except PlanningError as e:
                    error = error or e
            assert error is not None
            raise error

        # The right toe onto the box's face: weight on the left foot, the right foot lifted across.
        contact = anchor.contact_point.copy()
        box = object_pose.copy()
        # (The end of the approach: the slide's right foot is on the box throughout.)
        kf = keyframe(current, left[:2], right, left, box)
        phases.append(Phase("approach", kf, both))
        kf = keyframe(kf, left[:2], (right + contact) / 2 + swing_lift, left, box, swing=True)
        phases.append(Phase("approach", kf, left_only))
        kf = keyframe(kf, left[:2], contact, left, box)
        phases.append(Phase("approach", kf, both))
        steps = max(1, math.ceil(distance / SLIDE_STROKE))
        step = distance / steps
        for _ in range(steps):
            # The stroke: the weight over the left foot, the right foot lifted and pushed on with the box.
            kf = keyframe(kf, left[:2], contact + lift, left, box)
            phases.append(Phase("slide", kf, both, duration_s=0.3))
            contact = contact + np.array([*(u * step), 0.0])
            box = box.copy()
            box[:2] += u * step
            kf = keyframe(kf, left[:2], contact + lift, left, box)
            phases.append(Phase("slide", kf, both, duration_s=0.8))
            kf = keyframe(kf, left[:2], contact, left, box)
            phases.append(Phase("slide", kf, both, duration_s=0.3))
            # The left foot steps up: the weight onto the right foot, a swing, the weight back.
            new_left = np.array([*(contact[:2] + side * self.config.step_limits.stance_width - u * 0.12), ankle_z])
            kf = keyframe(kf, contact[:2], contact, left, box)
            phases.append(Phase("slide", kf, both))
            kf = keyframe(kf, contact[:2], contact, (left + new_left) / 2 + swing_lift, box, swing=True)
            phases.append(Phase("slide", kf, right_only))
            left = new_left
            kf = keyframe(kf, contact[:2], contact, left, box)
            phases.append(Phase("slide", kf, both))
            kf = keyframe(kf, left[:2], contact, left, box)
            phases.append(Phase("slide", kf, both))
        # Stand between the feet.
        kf = keyframe(kf, (left[:2] + contact[:2]) / 2, contact, left, box)
        phases.append(Phase("slide", kf, both))
        return phases

    def kick(self, start: Keyframe, obj: ObjectGeometry, goal: Goal) -> list[Phase]:
        """kick-ball: approach, the strike (back swing, then one swing through the ball), recover.

        The right foot swings from `KICK_BACK_SWING` behind its stance, through the ball, to
        `KICK_FOLLOW_THROUGH` past the contact in one phase, so that it meets the ball at speed
        (a phase starts and ends at rest: a strike that ended at the contact only pushed the ball).
        The swing's duration sets the speed: the ball must leave at `kick_speed` of the distance
        to the goal, and the foot's mean speed over the swing is that over `KICK_SPEED_GAIN`. The
        ankle stays `KICK_FOOT_LIFT` above its standing height (lower, the toe of a foot pitched
        a little in physics scrapes the floor and stops). The recover phase lasts the ball's roll;
        `predict_roll` writes the roll into the plan's object poses.
        """
        skill = goal.skill
        target = np.asarray(goal.position[:2], dtype=float)
        left0, _ = self.keyframes.feet(start)
        ankle_z = float(left0[2])
        anchor = kick_anchor(obj, target, foot_height=ankle_z + KICK_FOOT_LIFT)
        yaw = anchor.yaw
        u = anchor.direction
        object_pose = start.object_poses[0]
        phases = self.approach(start, obj, Stance(anchor.stance, yaw))
        current = phases[-1].end if phases else start
        left, right = self.keyframes.feet(current)
        pelvis_xy = current.pelvis_position[:2]
        back = right + np.array([*(-u * KICK_BACK_SWING), KICK_FOOT_LIFT])
        through = anchor.contact_point + np.array([*(u * KICK_FOLLOW_THROUGH), 0.0])
        distance = float(np.linalg.norm(target - obj.position[:2]))
        speed = kick_speed(distance)
        swing = float(np.linalg.norm((through - back)[:2]))
        swing_s = float(np.clip(swing * KICK_SPEED_GAIN / speed, KICK_MIN_SWING_S, KICK_MAX_SWING_S))
        fb = self.keyframes.foot_keyframe
        wound = fb(current, pelvis_xy, yaw, back, left, skill=skill, phase="strike", object_pose=object_pose)
        hit = fb(wound, pelvis_xy, yaw, through, left, skill=skill, phase="strike", object_pose=object_pose)
        down = fb(hit, pelvis_xy, yaw, right, left, skill=skill, phase="recover", object_pose=object_pose)
        # The swing at the speed the kick needs: ruckig's time under the plan's limits over the time wanted.
        natural = time_phase(wound, hit, self.config.limits).duration_s
        scale = max(1.0, natural / swing_s)
        foot_down = time_phase(hit, down, self.config.limits).duration_s
        return [
            *phases,
            Phase("strike", wound, (False, False, True, False), duration_s=0.4),
            Phase("strike", hit, (False, False, True, True), duration_s=swing_s, time_scale=scale),
            # Held there a moment: in physics the foot lags a fast swing and reaches the ball only now.
            Phase("strike", hit, (False, False, True, True), duration_s=KICK_THROUGH_HOLD_S),
            Phase("recover", down, (False, False, True, True)),
            # The ball's roll, as long as it lasts: `predict_roll` writes it over these frames.
            Phase("recover", down, (False, False, True, True), duration_s=max(0.1, speed / KICK_DECELERATION - foot_down)),
        ]


def kick_speed(distance: float) -> float:
    """The speed a kicked ball must leave at to roll ``distance`` m and stop (`oc_drake.rolling`), m/s."""
    return math.sqrt(2.0 * KICK_DECELERATION * max(float(distance), 0.0))


def predict_roll(reference: Reference, index: int, target: FloatArray) -> Reference:
    """``reference`` with object ``index`` rolling to ``target`` ((2,), m) as the rolling model stops a kicked ball.

    From the last frame before the final run of phases with one label (a kick's swing, before its
    recover) the ball leaves its pose there at `kick_speed` of the distance and decelerates at `KICK_DECELERATION` along the line to the
    target, resting there once stopped: what the monitor then compares the ball with. Before it,
    the plan's own (interpolated) poses stay.
    """
    poses = reference.object_poses.copy()
    first = int(np.flatnonzero(reference.phase != reference.phase[-1])[-1]) + 1
    p0 = poses[first - 1, index, :2].copy()  # where the swing left it, at the swing's last frame
    offset = np.asarray(target, dtype=float) - p0
    distance = float(np.linalg.norm(offset))
    if distance < 1e-9:
        return reference
    u = offset / distance
    v0 = kick_speed(distance)
    t = (np.arange(first, reference.num_frames) - (first - 1)) * reference.dt
    t_stop = v0 / KICK_DECELERATION
    travelled = np.where(t < t_stop, v0 * t - KICK_DECELERATION * t**2 / 2.0, distance)
    poses[first:, index, :2] = p0 + travelled[:, None] * u
    poses[first:, index, 3:] = poses[first - 1, index, 3:]
    return replace(reference, object_poses=poses)


def at_object(point: FloatArray, obj: ObjectGeometry) -> bool:
    """Whether ``point`` (the (3,) hands' midpoint, m) lies within `HANDS_AT_OBJECT` of the object's largest half extent."""
    return float(np.linalg.norm(point - obj.position)) < float(np.max(obj.half_extents)) + HANDS_AT_OBJECT


def _pose(position: FloatArray, yaw: float) -> FloatArray:
    return np.concatenate([position, yaw_quaternion(yaw)])


__all__: Sequence[str] = (
    "CARRY_PALM_HEIGHT",
    "HANDS_AT_OBJECT",
    "LIFT_CLEARANCE",
    "MAX_GRASP_HEIGHT",
    "PLACE_AGAIN_CLEARANCE",
    "PLACE_AGAIN_MAX_DISTANCE",
    "SkillPhases",
    "at_object",
)
