"""Contact anchors from object geometry: where the robot stands and where its hands or feet go.

All objects are upright (their z axis along the world's); their horizontal axes are the
candidate approach and push directions. Directions are unit 2-vectors in the floor plane.

Box (and ball) grasp: of the four horizontal face normals, the approach direction is the one
pointing most along the robot-to-object direction among those whose perpendicular face pair is
graspable (width within the hands' span); the hands go on that perpendicular pair of side
faces, at a height set by the object's size, pressed ``squeeze`` inside the face. The stance
is behind the object along the approach, at a reach distance that shrinks with grasp height.

Suitcase push: the push face is the one whose inward normal points most along the goal
direction; both palms on it at a hand height set by the suitcase's height; the pre-contact
stance is 0.4 m behind it. Slide box: the right foot against the face opposite the goal, the
stance 0.2 m behind. Kick ball: the right foot strikes the ball's back along the kick
direction, the stance beside and 0.2 m behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation, upright_frame

FloatArray = NDArray[np.float64]

MIN_GRASP_WIDTH = 0.12
"""Narrowest face-to-face width the two hands can hold, m."""
MAX_GRASP_WIDTH = 0.50
"""Widest, m (the hands' span at the G1's shoulder width)."""
SQUEEZE_DEPTH = 0.02
"""How far inside the face the hand spheres are commanded, m (the squeeze that makes the grip)."""
PRE_GRASP_CLEARANCE = 0.06
"""Palm distance outside the face before closing in, m."""
PUSH_PRE_CONTACT_DISTANCE = 0.4
"""Pelvis distance behind the suitcase's push face before contact, m (the paper's 0.4 m)."""
SLIDE_STANCE_DISTANCE = 0.2
"""Pelvis distance behind the box's back face before sliding, m (the paper's 0.2 m)."""
KICK_STANCE_DISTANCE = 0.2
"""Pelvis distance behind the ball before the kick, m."""


GRASP_BELOW_TOP = 0.07
"""How far below a box's top the palms hold it (at least 0.6 of its height up), m."""


def reach_distance(palm_height: float) -> float:
    """Horizontal pelvis-to-palm distance the G1 reaches comfortably at ``palm_height`` (m), m.

    Measured with the keyframe IK: low targets need a crouch and a forward pitch, which carry the
    hands further forward (0.40 m at 0.2 m height, 0.30 m at chest height).
    """
    return float(np.interp(palm_height, [0.2, 0.6, 1.0], [0.40, 0.35, 0.30]))


def body_clearance(palm_height: float) -> float:
    """Horizontal distance from the pelvis to the body's front at ``palm_height`` (m): thighs and knees low, torso high, m.

    A held object's near side must stay this far ahead of the pelvis: in a crouch the hip and
    knee links reach about 0.25 m forward (docs/closed_loop.md: what physics did without it).
    """
    return float(np.interp(palm_height, [0.2, 0.6, 1.0], [0.30, 0.20, 0.16]))


def hold_distance(palm_height: float, half_depth: float) -> float:
    """Pelvis-to-palm distance along the heading for palms at the middle of an object ``2 * half_depth`` deep, m."""
    return max(reach_distance(palm_height), half_depth + body_clearance(palm_height))


def half_depth(obj: ObjectGeometry, direction: FloatArray) -> float:
    """Half the object's extent along the horizontal ``direction`` (2,), m (a ball's radius)."""
    if obj.kind == "ball":
        return float(obj.half_extents[0])
    d = np.array([direction[0], direction[1], 0.0]) @ obj.rotation  # the direction in the object's frame
    return float(np.abs(d) @ obj.half_extents)


@dataclass(frozen=True)
class ObjectGeometry:
    """An object's pose and size, as the planner sees it.

    Attributes:
        kind: ``box``, ``suitcase`` or ``ball``.
        position: (3,) bounding-box centre, world, m.
        rotation: (3, 3) world rotation.
        half_extents: (3,) half sizes in the object frame, m (a ball's are all its radius).
    """

    kind: str
    position: FloatArray
    rotation: FloatArray
    half_extents: FloatArray

    @staticmethod
    def from_pose(kind: str, pose: FloatArray, half_extents: FloatArray) -> ObjectGeometry:
        """From a (7,) pose (position, quaternion).

        A box or suitcase lying on another face (tipped over by a drop: its frame's z horizontal or
        pointing down) is described in the frame of the same box whose z is its axis nearest world up,
        the axes and half extents relabelled together (a box is the same box under that relabelling), so
        `bottom`, `height` and the horizontal `axis` pair are the resting box's.
        """
        R = quat_to_rotation(pose[3:])
        half = np.asarray(half_extents, dtype=float)
        if kind != "ball":
            R, half = upright_frame(R, half)
        return ObjectGeometry(kind, np.asarray(pose[:3], dtype=float), R, half)

    @property
    def bottom(self) -> float:
        """Height of the lowest point, m."""
        return float(self.position[2] - self.half_extents[2])

    @property
    def height(self) -> float:
        """Full height, m."""
        return float(2 * self.half_extents[2])

    def axis(self, i: int) -> FloatArray:
        """The object's horizontal axis ``i`` (0: x, 1: y) projected on the floor, unit (2,)."""
        a = self.rotation[:2, i]
        return a / np.linalg.norm(a)


def heading(direction: FloatArray) -> float:
    """Yaw of a horizontal direction, rad."""
    return float(np.arctan2(direction[1], direction[0]))


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


@dataclass(frozen=True)
class HandAnchor:
    """A two-handed contact.

    Attributes:
        approach: (2,) unit direction the robot faces.
        stance: (2,) pelvis x, y, m.
        left_palm: (3,) world palm target of the left hand (at the squeeze depth), m.
        right_palm: (3,) same for the right hand.
        left_normal: (3,) unit direction the left palm faces (into the object).
        right_normal: (3,) same for the right hand.
        face_axis: the object axis (0: x, 1: y) normal to the contact faces; -1 for a ball.
        tangents: (2, 3) world directions of the hands' palm tangents (`oc_drake.planning.ik.PALM_TANGENT`)
            while they hold the object, or ``None`` (the hands may turn about their normals).
    """

    approach: FloatArray
    stance: FloatArray
    left_palm: FloatArray
    right_palm: FloatArray
    left_normal: FloatArray
    right_normal: FloatArray
    face_axis: int
    tangents: FloatArray | None = None

    @property
    def yaw(self) -> float:
        """Robot heading at the anchor, rad."""
        return heading(self.approach)

    def offset(self, distance: float) -> HandAnchor:
        """The palms moved ``distance`` (m) back out along their normals (for pre-grasp and release)."""
        return HandAnchor(
            self.approach,
            self.stance,
            self.left_palm - distance * self.left_normal,
            self.right_palm - distance * self.right_normal,
            self.left_normal,
            self.right_normal,
            self.face_axis,
            self.tangents,
        )


def _palm_inset() -> float:
    """Distance from a face to the palm point when the hand spheres press ``SQUEEZE_DEPTH`` into it, m."""
    return g1.HAND_SPHERE_RADIUS - SQUEEZE_DEPTH


def grasp_anchor(obj: ObjectGeometry, robot_xy: FloatArray, *, skill: str) -> HandAnchor:
    """Where to stand and put the hands to lift ``obj`` (a box or a ball) from ``robot_xy``."""
    return grasp_anchors(obj, robot_xy, skill=skill)[0]


BALL_APPROACH_TURNS = (0.0, np.pi / 4, -np.pi / 4, np.pi / 2, -np.pi / 2, 3 * np.pi / 4, -3 * np.pi / 4, np.pi)
"""The approach directions `grasp_anchors` offers for a ball: the robot-to-ball direction turned by these, rad."""


def grasp_anchors(obj: ObjectGeometry, robot_xy: FloatArray, *, skill: str) -> list[HandAnchor]:
    """Every grasp of ``obj`` from ``robot_xy``, best first (the approach nearest the robot-to-object direction).

    A box offers one approach per graspable face (up to four), a ball the robot-to-ball direction turned by
    `BALL_APPROACH_TURNS`. The first is `grasp_anchor`'s; the others serve when its stance is blocked (a box
    fallen beside a table, on the table's side).
    """
    to_object = _unit(obj.position[:2] - robot_xy)
    if obj.kind == "ball":
        r = float(obj.half_extents[0])
        if not MIN_GRASP_WIDTH <= 2 * r <= MAX_GRASP_WIDTH:
            raise PlanningError(
                f"{skill}: the ball's diameter {2 * r:.2f} m is outside the hands' span [{MIN_GRASP_WIDTH}, {MAX_GRASP_WIDTH}] m"
            )
        z = float(obj.position[2])
        d = r + _palm_inset()
        anchors = []
        for turn in BALL_APPROACH_TURNS:
            c, s = np.cos(turn), np.sin(turn)
            approach = np.array([c * to_object[0] - s * to_object[1], s * to_object[0] + c * to_object[1]])
            side = np.array([-approach[1], approach[0]])  # robot's left
            stance = obj.position[:2] - approach * hold_distance(z, r)
            left = np.array([*(obj.position[:2] + side * d), z])
            right = np.array([*(obj.position[:2] - side * d), z])
            anchors.append(HandAnchor(approach, stance, left, right, np.array([*-side, 0.0]), np.array([*side, 0.0]), -1))
        return anchors
    faces = []
    widths = []
    for axis in (0, 1):
        perp = 1 - axis
        width = 2 * float(obj.half_extents[perp])
        widths.append(width)
        if not MIN_GRASP_WIDTH <= width <= MAX_GRASP_WIDTH:
            continue
        for sign in (1.0, -1.0):
            a = sign * obj.axis(axis)
            faces.append((float(a @ to_object), a, axis))
    if not faces:
        raise PlanningError(
            f"{skill}: no graspable face pair: widths {widths[1]:.2f} m and {widths[0]:.2f} m are outside the hands' span "
            f"[{MIN_GRASP_WIDTH}, {MAX_GRASP_WIDTH}] m"
        )
    # Best first; ties keep the order above (the first face found wins, as it always has).
    faces.sort(key=lambda f: -f[0])
    return [_box_grasp(obj, approach, axis) for _, approach, axis in faces]


def _box_grasp(obj: ObjectGeometry, approach: FloatArray, axis: int) -> HandAnchor:
    """The grasp of a box approached along ``approach`` (its axis ``axis``, signed), the palms on the other two faces."""
    perp = 1 - axis
    side = np.array([-approach[1], approach[0]])
    # The object axis `perp` points to the robot's left or right: pick the face on the left for the left hand.
    lateral_axis = obj.axis(perp)
    half = float(obj.half_extents[perp])
    left_dir = lateral_axis if float(lateral_axis @ side) > 0 else -lateral_axis
    # High on the faces: the forearms and elbows stay above the box's top (docs/closed_loop.md).
    # The box then hangs below the palms' axis, a pendulum of about 1 Hz: in physics it swings,
    # by up to 50 degrees (see docs).
    z = obj.bottom + max(0.6 * obj.height, obj.height - GRASP_BELOW_TOP)
    d = half + _palm_inset()
    left = np.array([*(obj.position[:2] + left_dir * d), z])
    right = np.array([*(obj.position[:2] - left_dir * d), z])
    stance = obj.position[:2] - approach * hold_distance(z, half_depth(obj, approach))
    return HandAnchor(approach, stance, left, right, np.array([*-left_dir, 0.0]), np.array([*left_dir, 0.0]), axis)


@dataclass(frozen=True)
class PushAnchor:
    """A two-handed push on one face.

    Attributes:
        direction: (2,) unit push direction (the face's inward normal).
        pre_contact_stance: (2,) pelvis x, y 0.4 m behind the face, m.
        contact_stance: (2,) pelvis x, y at hand contact, m.
        left_palm: (3,) palm target of the left hand on the face, m.
        right_palm: (3,) same for the right.
        face_distance: distance from the object's centre to the push face, m.
    """

    direction: FloatArray
    pre_contact_stance: FloatArray
    contact_stance: FloatArray
    left_palm: FloatArray
    right_palm: FloatArray
    face_distance: float

    @property
    def yaw(self) -> float:
        """Robot heading while pushing, rad."""
        return heading(self.direction)


PUSH_MIN_HAND_HEIGHT = 0.35
"""The lowest the palms push at, m above the floor (a deeper crouch leaves the legs no reach to walk)."""
PUSH_TIP_SAFETY = 1.6
"""The palms push no higher than where this many times the force that slides the object would tip it (`push_anchor`)."""


def push_anchor(obj: ObjectGeometry, goal_xy: FloatArray, *, skill: str, sliding_friction: float | None = None) -> PushAnchor:
    """The face to push ``obj`` toward ``goal_xy`` and where hands and stance go.

    The palms go 70 % of the way up the face, but no higher than where a push of `PUSH_TIP_SAFETY`
    times what slides the object (its weight times ``sliding_friction``, the combined coefficient
    with its support, when given) would tip it over its leading bottom edge: ``force x height``
    against ``weight x half depth``. Pushed at 0.5 m along its 0.32 m depth, a suitcase at a
    combined friction of 0.32 tipped over (push-suitcase seed 103). Never below
    `PUSH_MIN_HAND_HEIGHT`.
    """
    to_goal = _unit(goal_xy - obj.position[:2])
    candidates = [(float(s * obj.axis(i) @ to_goal), s * obj.axis(i), i) for i in (0, 1) for s in (1.0, -1.0)]
    _, direction, axis = max(candidates, key=lambda c: c[0])
    face = float(obj.half_extents[axis])
    lateral = float(obj.half_extents[1 - axis])
    hand_height = obj.bottom + 0.7 * obj.height
    if sliding_friction is not None and sliding_friction > 0.0:
        hand_height = min(hand_height, obj.bottom + face / (PUSH_TIP_SAFETY * sliding_friction))
    hand_height = float(np.clip(hand_height, PUSH_MIN_HAND_HEIGHT, 0.95))
    if hand_height > obj.bottom + obj.height - 0.03:
        raise PlanningError(f"{skill}: the {obj.height:.2f} m object is too low to push with the hands")
    side = np.array([-direction[1], direction[0]])
    spread = min(0.13, lateral - 0.04)
    if spread < 0.04:
        raise PlanningError(f"{skill}: the push face is {2 * lateral:.2f} m wide, too narrow for two hands")
    face_centre = obj.position[:2] - direction * (face + g1.HAND_SPHERE_RADIUS - SQUEEZE_DEPTH)
    left = np.array([*(face_centre + side * spread), hand_height])
    right = np.array([*(face_centre - side * spread), hand_height])
    back_face = obj.position[:2] - direction * face
    return PushAnchor(
        direction,
        back_face - direction * PUSH_PRE_CONTACT_DISTANCE,
        face_centre - direction * reach_distance(hand_height),
        left,
        right,
        face,
    )


PUSH_DIRECT_MAX_ANGLE = math.radians(10.0)
"""A goal within this angle of a face's normal is pushed to straight (`push_legs`), rad. Beyond, the palms'
friction (0.32 between rubber and a suitcase: 18 degrees) would be most of what keeps them on the face."""


def push_legs(obj: ObjectGeometry, goal_xy: FloatArray) -> list[FloatArray]:
    """Where each straight push of ``obj`` toward ``goal_xy`` ends, (x, y) each: one or two legs.

    A push goes along the normal of the face the palms are on (two palms on one face push it;
    they cannot pull it sideways or turn it in place). With the goal within `PUSH_DIRECT_MAX_ANGLE`
    of the best face's normal, one push goes straight to it (the palms' friction takes the small
    sideways part). Otherwise the first leg moves it sideways, from the adjacent face along its
    normal, until the goal lies straight along the best face's normal; the second pushes it there.
    The long leg comes last so that the suitcase arrives the way the goal lies from it: a goal
    beneath a shelf (carry-push) is entered through the shelf's open side, not from beside it.
    """
    c = obj.position[:2]
    to_goal = np.asarray(goal_xy, dtype=float) - c
    distance = float(np.linalg.norm(to_goal))
    if distance == 0.0:
        return [np.asarray(goal_xy, dtype=float)]
    normal = max((s * obj.axis(i) for i in (0, 1) for s in (1.0, -1.0)), key=lambda n: float(n @ to_goal))
    along = float(normal @ to_goal)
    if math.acos(min(1.0, along / distance)) <= PUSH_DIRECT_MAX_ANGLE:
        return [np.asarray(goal_xy, dtype=float)]
    return [c + (to_goal - normal * along), np.asarray(goal_xy, dtype=float)]


@dataclass(frozen=True)
class FootAnchor:
    """A foot contact (slide or kick).

    Attributes:
        direction: (2,) unit direction the object is to move.
        stance: (2,) pelvis x, y before the contact, m.
        contact_point: (3,) where the right ankle-roll origin goes at contact, m.
    """

    direction: FloatArray
    stance: FloatArray
    contact_point: FloatArray

    @property
    def yaw(self) -> float:
        """Robot heading, rad."""
        return heading(self.direction)


FOOT_TOE = 0.12
"""Toe of the sole ahead of the ankle-roll origin, m (`SOLE_POINTS`' toe)."""


def slide_anchor(obj: ObjectGeometry, goal_xy: FloatArray, *, foot_height: float) -> FootAnchor:
    """The right foot's contact on the face opposite the goal direction, stance 0.2 m behind it."""
    to_goal = _unit(goal_xy - obj.position[:2])
    candidates = [(float(s * obj.axis(i) @ to_goal), s * obj.axis(i), i) for i in (0, 1) for s in (1.0, -1.0)]
    _, direction, axis = max(candidates, key=lambda c: c[0])
    back = obj.position[:2] - direction * float(obj.half_extents[axis])
    side = np.array([-direction[1], direction[0]])
    contact = back - direction * FOOT_TOE
    stance = back - direction * SLIDE_STANCE_DISTANCE + side * 0.12  # right foot in line with the box centre
    return FootAnchor(direction, stance, np.array([*contact, foot_height]))


def kick_anchor(obj: ObjectGeometry, goal_xy: FloatArray, *, foot_height: float) -> FootAnchor:
    """The right foot strikes the ball's back toward ``goal_xy``; the stance is 0.2 m behind, beside the ball."""
    direction = _unit(goal_xy - obj.position[:2])
    side = np.array([-direction[1], direction[0]])
    r = float(obj.half_extents[0])
    contact = obj.position[:2] - direction * (r + FOOT_TOE)
    stance = obj.position[:2] - direction * (r + KICK_STANCE_DISTANCE) + side * 0.12
    return FootAnchor(direction, stance, np.array([*contact, foot_height]))
