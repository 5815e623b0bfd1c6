"""The assisted executor's controller, in numpy: joint PD targets with static feedforward, and a pelvis wrench.

Until CF-Track is trained, the ``assisted`` executor makes the physical closed loop real:

1. **Joints.** PD toward the planned joint positions and velocities, with a static
   feedforward carried as an offset of the PD targets (``q* = q_plan + tau / kp``, as the
   standing controller does, so Drake's and MuJoCo's PD inputs carry it). ``tau`` holds the
   planned pose against gravity with the feet loaded as the plan's contacts say, and makes
   the hands squeeze the object they hold: each palm presses with the normal force that
   friction needs to carry the object's weight (times a safety factor) and lifts half of
   what of it the plan has off its support (`carried_fraction`: nothing where the object
   rests, at the grasp and at the place). These are torques the robot's own motors give;
   the G1's published gains are too soft to hold a pose or a box without them (see
   `oc_drake.standing`, ``g1_facts.md``).
2. **Pelvis wrench ("marionette").** A spring-damper force and torque on the pelvis toward
   the planned pelvis pose, each clipped to a bound. This is the assist: no robot has it.
   The executor integrates the force norm (N s) and the torque norm (N m s) and every run
   reports them, so nobody mistakes the assisted loop for a controller that could run on
   hardware.

Two rates, both here and simulator-free: at 50 Hz `AssistedController` makes an
`AssistCommand`, whose servo part is a `ServoCommand`; at the physics rate `servo_step`
turns the last `ServoCommand` and the measured state into the PD desired state and an
`AssistOutput` (the wrench and the impulses so far). The Drake executor
(`oc_drake.systems.assisted_executor`) and a MuJoCo env run the same step; ``scale``
there multiplies the wrench (an assist curriculum). Both structures have a flat form for
a simulator's state vector, and only their ``to_vector`` / ``from_vector`` know its layout.

Objects move only through contact: nothing here touches them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import sqrt
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from oc_drake.kinematics import sole_points_in_foot
from oc_drake.models import g1
from oc_drake.models.objects import combined_friction
from oc_drake.models.scene import FloorSpec
from oc_drake.reference import Reference
from oc_drake.spatial import (
    quat_to_rotation,
    quat_to_rotation_entries,
    relative_yaw,
    rotation_error,
    rotation_vector_between,
    yaw_of_rotation,
    yaw_rotation,
)
from oc_drake.state import ObjectStates, RobotState
from oc_drake.statics import center_of_mass_of, mass_model, static_torques
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S

FloatArray = NDArray[np.float64]
G = 9.81
ARM_JOINTS = np.array([any(k in n for k in ("shoulder", "elbow", "wrist")) for n in g1.JOINT_NAMES])
"""(29,) which canonical joints belong to the arms."""
HAND_FRICTION = 0.8
"""Friction coefficient of the rubber hands (`oc_drake.models.drake_builder`)."""
DEFAULT_SUPPORT_FRICTION = FloorSpec().friction
"""The friction of a scene's floor unless it gives one (`oc_drake.models.scene.FloorSpec`)."""


@dataclass(frozen=True)
class AssistGains:
    """Gains and bounds of the assisted executor.

    The servo is explicit, at the physics rate (5 ms): its damping must keep ``kd h / m``
    (and ``kd h / I``) well below 2 for the body it pushes, or that body chatters.
    The pelvis alone is light (3.8 kg, 0.01 kg m^2), so:

    - the force acts on the pelvis (``kd_force`` 200 N s/m: 0.26 of the bound);
    - the tilt (pitch and roll) is corrected by a couple: a horizontal force on the torso
      and its opposite on the pelvis, 0.4 m apart, which lets the tilt damping reach
      hundreds of N m s/rad (the bound is ``2 m d^2 / h`` = 240 for the pelvis) where a
      torque on the pelvis alone allows 4;
    - the yaw (about the pelvis-to-torso axis, which a couple cannot turn) is a torque on
      the pelvis, weak (``kd_yaw`` 2 N m s/rad).

    Attributes:
        kp_force: pelvis force per m of position error, N/m.
        kd_force: per m/s of velocity error, N s/m.
        max_force: bound on the force's norm, N (about 0.6 of the G1's weight by default).
        kp_tilt: the couple's torque per rad of pelvis tilt error (pitch, roll), N m/rad.
        kd_tilt: per rad/s of tilt-rate error, N m s/rad.
        kp_yaw: pelvis yaw torque per rad of yaw error, N m/rad.
        kd_yaw: per rad/s of yaw-rate error, N m s/rad.
        max_torque: bound on the norm of the whole assist torque (couple plus yaw), N m.
        grip_safety: squeeze force over the least force friction needs to hold the object. Higher
            squeezes saturate the 5 N m wrists and let the box turn in the hands (docs/closed_loop.md
            has the squeezes tried and what each did).
        min_squeeze: the least squeeze per hand, N (a light object still needs a firm grip).
        kp_hold: torque the hands put on a held object per rad of its tilt about the palms' axis
            from its planned orientation, N m/rad (the robot's own joints, through the grip).
            Two palms are a hinge: held above its centre of mass a box is a pendulum of about
            1 Hz, near the stepping rate, and swung by up to 50 degrees without this.
        kd_hold: per rad/s of the object's rate about that axis, N m s/rad.
        max_hold_torque: bound on that torque, N m (about what the grip's friction can pass).
        push_safety: the push's force on an object over the least force that slides it on its
            support (its weight times the combined friction), split over the two palms
            (`AssistedController.pushed_object`); 0 turns the push feedforward off.
        stiffness_scale: extra joint stiffness, as a multiple of each actuator's ``kp``,
            added by the executor at the physics rate (`joint_servo_targets`). The published
            gains give the arms a bandwidth of about 1 Hz under their own inertia, too slow to
            follow a crouch. No extra
            damping: the actuators' own (implicit) damping stays, and explicit damping on a
            wrist's 5 g m^2 would chatter at 5 ms.
        arm_stiffness_scale: the same for the arm joints (shoulders, elbows, wrists).
        kp_push_yaw: while both palms push, the torque about z the push aims to put on the object per
            rad of its measured heading off the planned one, N m/rad. The palms share the push
            unequally to give it (`push_split`): a suitcase pushed straight turns on its own (its
            floor contact is never even), and an equal split never turns it back. 0 turns it off.
        kd_push_yaw: per rad/s of the object's yaw rate, N m s/rad.
        palm_rate: while the planned palms close on an object they straddle (`grasp_window`, the
            hand contacts still off), how fast the arm targets move to put the measured palms where
            the plan has them, in the face's plane (vertical and along the approach; not along the
            squeeze): the integral gain of `AssistedController.palm_offsets`, 1/s. In a crouch the
            arms fell 3 to 9 cm short and low at the grasp, and a box held at or below its centre
            of mass turned over in the hands as it was lifted (docs/closed_loop.md). 0 turns it off.
        max_palm_offset: bound on each arm joint's offset, rad.
    """

    kp_force: float = 2000.0
    kd_force: float = 200.0
    max_force: float = 200.0
    kp_tilt: float = 400.0
    kd_tilt: float = 40.0
    kp_yaw: float = 100.0
    kd_yaw: float = 2.0
    max_torque: float = 80.0
    grip_safety: float = 2.0
    min_squeeze: float = 10.0
    kp_hold: float = 5.0
    kd_hold: float = 1.0
    max_hold_torque: float = 3.0
    push_safety: float = 1.3
    stiffness_scale: float = 3.0
    arm_stiffness_scale: float = 3.0
    kp_push_yaw: float = 20.0
    kd_push_yaw: float = 5.0
    palm_rate: float = 2.5
    max_palm_offset: float = 0.4

    def stiffness(self, error: FloatArray) -> FloatArray:
        """(29,) the extra stiffness's target offset for a joint ``error`` (plan - measured), rad."""
        return np.where(ARM_JOINTS, self.arm_stiffness_scale, self.stiffness_scale) * error

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"AssistGains.{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class AssistCommand:
    """One tick of the assisted executor.

    Attributes:
        joint_targets: (29,) PD position targets (plan + feedforward / kp), rad.
        joint_velocities: (29,) PD velocity targets (the plan's), rad/s.
        feedforward: (29,) the static torques the targets carry, N m.
        pelvis: (13,) the planned pelvis position (3), quaternion (4), linear and angular
            velocity (3 + 3, world) at the tick: the target of `pelvis_wrench`.
        squeeze: (2,) normal force each hand is set to press with (0 when not grasping), N.
        grasped: the object the hands squeeze, or ``None``.
        pushed: the object the palms push (both on one face, the plan moving it), or ``None``.
        push_force: (3,) the force the two palms together put on it, world frame, N (zero when none).
    """

    joint_targets: FloatArray
    joint_velocities: FloatArray
    feedforward: FloatArray
    pelvis: FloatArray
    squeeze: FloatArray
    grasped: str | None
    pushed: str | None = None
    push_force: FloatArray = field(default_factory=lambda: np.zeros(3))


PUSH_REACH_M = 0.08
"""A palm pushes an object when its planned point is at most this far from the object's planned bounding box, m."""
PUSH_LOOKAHEAD_FRAMES = 10
"""The push's direction is the planned motion of the object's centre over this many frames ahead (0.2 s)."""
PUSH_MIN_MOTION_M = 1e-3
"""Less planned motion than this over `PUSH_LOOKAHEAD_FRAMES` is no push (the hands just rest on the face), m."""
PUSH_TIP_MARGIN = 0.8
"""The push's force stays below this share of the force that, at the palms' height, tips the object over its leading edge."""
PUSH_SPLIT_MAX = 0.4
"""The most one palm's share of a push moves from half (`push_split`): each palm keeps at least 0.1 of it."""
GRASP_WINDOW_REACH_M = 0.12
"""The planned palms straddle an object (`AssistedController.grasp_window`) only within this of its planned box, m (a pre-grasp stands 7.5 cm off)."""
PALM_JOINTS = np.array([any(k in n for k in ("shoulder", "elbow")) for n in g1.JOINT_NAMES])
"""(29,) the joints `AssistedController.palm_offsets` moves: shoulders and elbows (the wrists keep the palms' facing)."""
PALM_DAMPING = 0.05
"""Damping of the palms' least-squares step (`palm_offsets`), m: below it the step stays bounded near a singular arm."""
PALM_OFFSET_DECAY = 0.9
"""Outside a grasp window the palm offsets shrink by this factor a tick (gone in about half a second)."""

_SOLE_POINTS = sole_points_in_foot()

SOLE_TOE_POINT = np.array([0.13, 0.0, g1.SOLE_Z + 0.01])
"""The front of the sole's toe capsules in the ankle-roll frame, m (`g1`'s sole primitives: to x 0.12, radius 0.01)."""

FOOT_SUPPORT_MAX_HEIGHT_M = 0.01
"""A foot the plan has in contact, lifted more than this off the floor (its planned sole, m) and at an object, carries no weight.

Such a flag is a contact with the object (the kick's strike, the slide's lifted foot), not with
the floor. A lifted foot away from any object (a walk's land phase, coming down) keeps its share,
as it did before this rule: walks stay as they were measured.
"""

FOOT_OBJECT_REACH_M = 0.3
"""... "at an object": a sole point within this of its planned box, m (a kick's swing starts 0.2 m behind the ball)."""

LIFT_RAMP_M = 0.02
"""The hands lift all of a held object's weight once the plan has it this far above where it rests, m (`carried_fraction`)."""


def carried_fraction(ref: Reference, k: int, index: int) -> float:
    """The share of object ``index``'s weight the hands carry at frame ``k`` of a plan in which both hands hold it, in [0, 1].

    Where it rests is its planned height where the hands take it and where they let it go (the
    ends of the run of frames with both hands on that contains ``k``): nothing on its support,
    all of it from `LIFT_RAMP_M` above either, linear between: the hands push up no weight that
    the support carries (docs/closed_loop.md has the carry-box runs with and without it).
    """
    on = ref.contacts[:, 0] & ref.contacts[:, 1]
    off = np.flatnonzero(~on)
    before, after = off[off < k], off[off > k]
    first = int(before[-1]) + 1 if before.size else 0
    last = int(after[0]) - 1 if after.size else ref.num_frames - 1
    z = ref.object_poses[:, index, 2]
    above = min(float(z[k] - z[first]), float(z[k] - z[last]))
    return float(np.clip(above / LIFT_RAMP_M, 0.0, 1.0))


def _clip_norm(v: FloatArray, bound: float) -> FloatArray:
    n = sqrt(float(np.dot(v, v)))  # what np.linalg.norm computes for a vector
    return v * (bound / n) if n > bound else v


def _box_gaps(points: FloatArray, centre: FloatArray, R: FloatArray, half: FloatArray) -> FloatArray:
    """(...,) the distance of each of ``points`` ((..., 3), world) to the box at ``centre``, ``R`` with half extents ``half`` (0 inside), m."""
    local = (points - centre) @ R  # the points in the box's frame
    return np.asarray(np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=-1), dtype=np.float64)


class AssistedController:
    """The assisted executor's core: a reference frame and the measured state in, an `AssistCommand` out.

    Args:
        masses: object name -> mass, kg (the objects the hands may hold).
        frictions: object name -> Coulomb friction coefficient.
        gains: gains and bounds.
        half_extents: object name -> the half extents of its bounding box in its own frame, m
            (`oc_drake.models.objects.half_extents`); required for every object of ``masses``.
        support_friction: the Coulomb friction of what a pushed object slides on (the scene's
            floor), combined with the object's own by Drake's rule for the push's force.

    Raises:
        ValueError: ``half_extents`` lacks an object of ``masses``, or gives one that is not 3 positive numbers.
    """

    def __init__(
        self,
        masses: dict[str, float],
        frictions: dict[str, float],
        gains: AssistGains | None = None,
        *,
        half_extents: dict[str, tuple[float, float, float]] | None = None,
        support_friction: float = DEFAULT_SUPPORT_FRICTION,
    ) -> None:
        if not (np.isfinite(support_friction) and support_friction >= 0.0):
            raise ValueError(f"AssistedController.support_friction: must be finite and >= 0, got {support_friction!r}")
        self.support_friction = float(support_friction)
        self.masses = dict(masses)
        self.frictions = dict(frictions)
        self.gains = gains or AssistGains()
        extents = dict(half_extents or {})
        self.half_extents: dict[str, FloatArray] = {}
        for name in self.masses:
            if name not in extents:
                raise ValueError(f"AssistedController.half_extents: no entry for object {name!r} (it has a mass)")
            h = np.asarray(extents[name], dtype=float)
            if h.shape != (3,) or not np.all(np.isfinite(h)) or not np.all(h > 0):
                raise ValueError(f"AssistedController.half_extents[{name!r}]: expected 3 positive numbers, got {extents[name]!r}")
            self.half_extents[name] = h
        self._mm = mass_model()

    def grasped_object(self, ref: Reference, k: int, palms: FloatArray) -> str | None:
        """The object both planned palms hold from opposite sides at frame ``k``, or ``None``.

        Opposite sides: the object's centre lies between the palms along the line through them
        (10 % to 90 % of the way), and that line passes through the object, the point of it
        nearest the centre inside the planned bounding box. Two palms side by side on one face
        (a push) pass the first test and fail the second: the line runs along the face, outside.
        Read as a grasp, a two-handed push got the grip's squeeze, the hands driven apart with
        184 N each for a 6 kg suitcase at friction 0.2 (push-suitcase seed 0), the arms flung
        off the face.
        """
        if not (ref.contacts[k, 0] and ref.contacts[k, 1]):
            return None
        return self._straddled(ref, k, palms)

    def grasp_window(self, ref: Reference, k: int, palms: FloatArray) -> str | None:
        """The object the planned palms straddle at frame ``k``, contacts on or not: closing on it, holding it, letting go.

        The same opposite-sides test as `grasped_object`, both palms within `GRASP_WINDOW_REACH_M`
        of the object's planned box. The window of `palm_offsets`.
        """
        return self._straddled(ref, k, palms, reach=GRASP_WINDOW_REACH_M)

    def _straddled(self, ref: Reference, k: int, palms: FloatArray, reach: float | None = None) -> str | None:
        """The object whose planned box the line through ``palms`` passes through between them (`grasped_object`)."""
        span = palms[1] - palms[0]
        length2 = float(span @ span)
        if length2 < 1e-6:
            return None
        best, best_d = None, np.inf
        for i, name in enumerate(ref.object_names):
            if name not in self.masses:
                continue
            c = ref.object_poses[k, i, :3]
            t = float((c - palms[0]) @ span) / length2
            nearest = palms[0] + t * span
            d = float(np.linalg.norm(nearest - c))
            if not (0.1 < t < 0.9 and d < best_d):
                continue
            R = quat_to_rotation(ref.object_poses[k, i, 3:])
            local = R.T @ (nearest - c)
            if not np.all(np.abs(local) <= self.half_extents[name]):
                continue
            if reach is not None and float(np.max(_box_gaps(palms, c, R, self.half_extents[name]))) > reach:
                continue
            best, best_d = name, d
        return best

    def palm_offsets(self, ref: Reference, k: int, robot: RobotState, offsets: FloatArray) -> FloatArray:
        """(29,) the arm targets' offsets one control tick on: the palms servoed onto the plan's, in a grasp window.

        Inside `grasp_window`, each palm's error (the planned palm, from the plan's configuration,
        minus the measured one, from the measured configuration: so the error holds what the
        pelvis's and the legs' shortfall add to the arms') less its part along the line between the
        planned palms (the squeeze's direction, which the grip's feedforward owns) moves that arm's shoulder and elbow targets
        (`PALM_JOINTS`) by a damped least-squares step, at ``palm_rate`` per second, each offset
        clipped to ``max_palm_offset``. Outside a window the offsets shrink by `PALM_OFFSET_DECAY`
        a tick. Other joints keep 0. Once the plan's hand contacts are on, the offsets hold: the
        palms are servoed while they close on the object, not while they lift it (servoed through
        a lift, the loaded arms oscillated and swung a box by 45 degrees).

        Args:
            ref: the plan's reference.
            k: the frame of the tick.
            robot: the measured state.
            offsets: (29,) the offsets of the tick before, rad.
        """
        g = self.gains
        offsets = np.asarray(offsets, dtype=np.float64)
        if g.palm_rate == 0.0:
            return np.zeros(g1.NUM_JOINTS)
        k = int(np.clip(k, 0, ref.num_frames - 1))
        planned = self._palms(self._mm.pose(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k]))
        if self.grasp_window(ref, k, planned) is None:
            return offsets * PALM_OFFSET_DECAY
        if ref.contacts[k, 0] or ref.contacts[k, 1]:
            return offsets.copy()  # held: servoing a loaded arm through the lift swung the box by 45 degrees
        pose = self._mm.pose(robot.base_position, robot.base_quaternion, robot.joint_positions)
        measured = self._palms(pose)
        n = planned[1] - planned[0]
        n /= max(float(np.linalg.norm(n)), 1e-9)
        out = offsets.copy()
        for h in (0, 1):
            e = planned[h] - measured[h]
            e -= float(e @ n) * n
            joints = np.flatnonzero(PALM_JOINTS & self._mm.tracked_distal[:, 1 + h])
            J = np.cross(pose.axes[joints], measured[h] - pose.origins[joints]).T  # (3, J)
            step = J.T @ np.linalg.solve(J @ J.T + PALM_DAMPING**2 * np.eye(3), e)
            out[joints] += g.palm_rate * CONTROL_PERIOD_S * step
        return np.clip(out, -g.max_palm_offset, g.max_palm_offset)

    @staticmethod
    def _palms(pose: Any) -> FloatArray:
        """(2, 3) the left and right palm points of ``pose`` (`MassModel.pose`), world, m."""
        return g1.palm_points(pose.tracked_p[1:3], pose.tracked_R[1:3])

    def pushed_object(self, ref: Reference, k: int, palms: FloatArray) -> tuple[str | None, FloatArray]:
        """The object both planned palms push at frame ``k`` and the force they put on it together (world, N).

        A push: both hand contacts on, both palm points within `PUSH_REACH_M` of the object's
        planned bounding box, and the plan moving the object's centre by at least
        `PUSH_MIN_MOTION_M` over the next `PUSH_LOOKAHEAD_FRAMES` frames. The force is
        horizontal, along that motion, of ``push_safety`` times what slides the object (its weight
        times its friction with the support combined with the support's), but at most
        `PUSH_TIP_MARGIN` of what would tip it over its leading bottom edge from the palms' height
        (a tall, thin suitcase pushed high tips before it slides). Without it the arms
        held the hands where the plan had them and nothing more: on push-suitcase seed 0 the
        palms stopped at the suitcase's face and it never moved (docs/closed_loop.md).
        Grasped objects are not pushed (`grasped_object` comes first).
        """
        if not (ref.contacts[k, 0] and ref.contacts[k, 1]):
            return None, np.zeros(3)
        return self._push_on(ref, k, palms)

    def foot_pushed_object(self, ref: Reference, k: int, toe: FloatArray) -> tuple[str | None, FloatArray]:
        """The object the planned right toe pushes at frame ``k`` (slide-box) and the force on it (world, N).

        The same test and force as `pushed_object`, for the right foot's contact on and its toe
        point (``toe``, (3,)) at the object's box.
        """
        if not ref.contacts[k, 3]:
            return None, np.zeros(3)
        return self._push_on(ref, k, np.asarray(toe, dtype=float)[None])

    def _push_on(self, ref: Reference, k: int, points: FloatArray) -> tuple[str | None, FloatArray]:
        """The object that ``points`` ((P, 3), all within reach of it) push at frame ``k``, and the force."""
        none = (None, np.zeros(3))
        if self.gains.push_safety == 0.0:
            return none
        ahead = min(k + PUSH_LOOKAHEAD_FRAMES, ref.num_frames - 1)
        best, best_gap, best_force = None, np.inf, np.zeros(3)
        for i, name in enumerate(ref.object_names):
            if name not in self.masses:
                continue
            c = ref.object_poses[k, i, :3]
            R = quat_to_rotation(ref.object_poses[k, i, 3:])
            gap = float(np.max(_box_gaps(points, c, R, self.half_extents[name])))
            motion = ref.object_poses[ahead, i, :2] - c[:2]
            distance = float(np.hypot(motion[0], motion[1]))
            if gap > PUSH_REACH_M or distance < PUSH_MIN_MOTION_M or gap >= best_gap:
                continue
            mu = combined_friction(self.frictions[name], self.support_friction)
            weight = self.masses[name] * G
            u = np.array([motion[0] / distance, motion[1] / distance, 0.0])
            half = self.half_extents[name]
            # Tipping over the leading bottom edge: force x palm height above the bottom against
            # weight x the half depth along the push (both about that edge, the object upright).
            depth = float(np.abs(R.T @ u) @ half)
            bottom = float(c[2] - np.abs(R[2]) @ half)
            lever = float(np.mean(points[:, 2])) - bottom
            magnitude = self.gains.push_safety * mu * weight
            if lever > 0.0:
                magnitude = min(magnitude, PUSH_TIP_MARGIN * weight * depth / lever)
            best, best_gap = name, gap
            best_force = u * magnitude
        return (best, best_force) if best is not None else none

    def __call__(self, ref: Reference, k: int, objects: ObjectStates | None = None) -> AssistCommand:
        """The command for reference frame ``k`` (clipped to the reference).

        It depends on the plan alone, but for the hold torque on a grasped object, which needs
        the objects' measured states (``objects``; none: no hold torque).
        """
        k = int(np.clip(k, 0, ref.num_frames - 1))
        k1 = min(k + 1, ref.num_frames - 1)
        dt = ref.dt
        q_plan = ref.joint_positions[k]
        v_plan = (ref.joint_positions[k1] - q_plan) / dt
        p_plan, quat_plan = ref.pelvis_position[k], ref.pelvis_quaternion[k]
        pose = self._mm.pose(p_plan, quat_plan, q_plan)
        palms = self._palms(pose)
        forces: list[tuple[int, FloatArray, FloatArray]] = []
        torques: list[tuple[int, FloatArray]] = []
        squeeze = np.zeros(2)
        grasped = self.grasped_object(ref, k, palms)
        carried = 0.0
        if grasped is not None:
            mass = self.masses[grasped]
            mu = combined_friction(HAND_FRICTION, self.frictions[grasped])
            normal = max(self.gains.min_squeeze, self.gains.grip_safety * mass * G / (2.0 * max(mu, 1e-3)))
            n = palms[1] - palms[0]
            n[2] = 0.0
            n /= max(float(np.linalg.norm(n)), 1e-9)
            # The hands lift the weight the plan has off its support: none where it rests (the grasp
            # and the place), all of it from `LIFT_RAMP_M` above.
            mass *= carried_fraction(ref, k, ref.object_names.index(grasped))
            lift = np.array([0.0, 0.0, mass * G / 2.0])
            # The forces of the object on the hands: it pushes each palm outwards and pulls it down.
            forces.append((1, palms[0], -(normal * n + lift)))
            forces.append((2, palms[1], -(-normal * n + lift)))
            if objects is not None and grasped in objects.names:
                hold = self._hold_torque(ref, k, grasped, objects, n)
                torques = [(1, -hold / 2.0), (2, -hold / 2.0)]  # the object's reaction on each hand
            squeeze[:] = normal
            carried = mass
            pushed, push_force = None, np.zeros(3)
        else:
            pushed, push_force = self.pushed_object(ref, k, palms)
            if pushed is not None:
                # The object's reaction on each palm: its share of the push, backwards.
                share = self.push_split(ref, k, pushed, palms, push_force, objects)
                forces.append((1, palms[0], -push_force * share))
                forces.append((2, palms[1], -push_force * (1.0 - share)))
            else:
                toe = pose.tracked_p[4] + pose.tracked_R[4] @ SOLE_TOE_POINT
                pushed, push_force = self.foot_pushed_object(ref, k, toe)
                if pushed is not None:
                    forces.append((4, toe, -push_force))  # the object's reaction on the right toe
        forces.extend(self._feet_forces(ref, k, pose, carried))
        tau = static_torques(pose, forces, torques)
        targets = q_plan + tau / g1.KP
        R_plan = quat_to_rotation(quat_plan)
        w_plan = rotation_error(quat_to_rotation(ref.pelvis_quaternion[k1]), R_plan) / dt
        pelvis = np.concatenate([p_plan, quat_plan, (ref.pelvis_position[k1] - p_plan) / dt, w_plan])
        return AssistCommand(targets, v_plan, tau, pelvis, squeeze, grasped, pushed, push_force)

    def push_split(
        self, ref: Reference, k: int, name: str, palms: FloatArray, force: FloatArray, objects: ObjectStates | None
    ) -> float:
        """The left palm's share of a two-handed push on ``name`` (the right's is the rest).

        Half, unless the object's measured heading is off the plan's at frame ``k``: then the palms
        push unequally, so that the push turns it back, ``kp_push_yaw`` N m per rad of the error
        and ``kd_push_yaw`` per rad/s of its yaw rate. Moving ``a`` of the push from the right palm
        to the left one turns the object by ``a ((p_left - p_right) x force)_z`` about z, whatever
        the point it turns about. The share stays within `PUSH_SPLIT_MAX` of half. Without the
        measured ``objects`` (or with both gains 0) it is half.
        """
        g = self.gains
        if objects is None or name not in objects.names or (g.kp_push_yaw == 0.0 and g.kd_push_yaw == 0.0):
            return 0.5
        j = objects.names.index(name)
        planned = ref.object_poses[k, ref.object_names.index(name), 3:]
        error = float(relative_yaw(objects.poses[j, 3:], planned))
        demand = -(g.kp_push_yaw * error + g.kd_push_yaw * float(objects.velocities[j, 5]))
        d = palms[0] - palms[1]
        lever = float(d[0] * force[1] - d[1] * force[0])
        if abs(lever) < 1e-6:
            return 0.5
        return 0.5 + float(np.clip(demand / lever, -PUSH_SPLIT_MAX, PUSH_SPLIT_MAX))

    def _hold_torque(self, ref: Reference, k: int, name: str, objects: ObjectStates, axis: FloatArray) -> FloatArray:
        """(3,) the torque the hands put on held object ``name``: back toward its planned tilt about ``axis``."""
        g = self.gains
        planned = ref.object_poses[k, ref.object_names.index(name)]
        j = objects.names.index(name)
        error = float(rotation_error(quat_to_rotation(planned[3:]), quat_to_rotation(objects.poses[j, 3:])) @ axis)
        rate = float(objects.velocities[j, 3:] @ axis)
        return _clip_norm((g.kp_hold * error - g.kd_hold * rate) * axis, g.max_hold_torque)

    def _at_object(self, ref: Reference, k: int, soles: FloatArray) -> NDArray[np.bool_]:
        """(2,) whether each foot's sole points ((2, P, 3)) lie within `FOOT_OBJECT_REACH_M` of an object's planned box at frame ``k``."""
        near = np.zeros(2, dtype=bool)
        for i, name in enumerate(ref.object_names):
            if name not in self.half_extents:
                continue
            R = quat_to_rotation(ref.object_poses[k, i, 3:])
            gaps = _box_gaps(soles, ref.object_poses[k, i, :3], R, self.half_extents[name])  # (2, P)
            near |= gaps.min(axis=1) <= FOOT_OBJECT_REACH_M
        return near

    def _feet_forces(self, ref: Reference, k: int, pose, carried: float) -> list[tuple[int, FloatArray, FloatArray]]:  # type: ignore[no-untyped-def]
        """The ground's push on the feet the plan has in contact and on the floor, under the planned centre of mass."""
        soles = pose.tracked_p[3:5, None, :] + np.einsum("fij,pj->fpi", pose.tracked_R[3:5], _SOLE_POINTS)
        lifted = soles[:, :, 2].min(axis=1) > FOOT_SUPPORT_MAX_HEIGHT_M
        on = ref.contacts[k, 2:4] & ~(lifted & self._at_object(ref, k, soles))
        if not on.any():
            return []
        com = center_of_mass_of(pose)
        feet = pose.tracked_p[3:5]
        R_yaw = yaw_rotation(float(yaw_of_rotation(pose.tracked_R[0])))
        weight = (self._mm.total_mass + carried) * G
        if on.all():
            # Split the weight by where the centre of mass lies between the feet (sideways).
            across = R_yaw.T @ (feet[1] - feet[0])
            rel = R_yaw.T @ (com - feet[0])
            share_right = float(np.clip(rel[1] / across[1], 0.0, 1.0)) if abs(across[1]) > 1e-3 else 0.5
            shares = np.array([1.0 - share_right, share_right])
        else:
            shares = on.astype(float)
        out = []
        for s in (0, 1):
            if shares[s] <= 0.0:
                continue
            local = R_yaw.T @ (com - feet[s])
            # The centre of pressure under the centre of mass, kept inside the sole.
            cop_local = np.array([np.clip(local[0], -0.05, 0.10), 0.0 if on.all() else np.clip(local[1], -0.03, 0.03), 0.0])
            cop = feet[s] + R_yaw @ cop_local
            cop[2] = feet[s, 2] + g1.SOLE_Z
            out.append((3 + s, cop, np.array([0.0, 0.0, shares[s] * weight])))
        return out


def _layout(fields: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    """Each named field's slice in a flat vector that stores ``fields`` one after the other."""
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


def _flat(vector: FloatArray, size: int, owner: str) -> FloatArray:
    """A float64 copy of ``vector``, checked to hold ``size`` entries (``owner`` names the layout in the error)."""
    v = np.array(vector, dtype=np.float64).reshape(-1)
    if v.shape != (size,):
        raise ValueError(f"{owner}.from_vector: expected {size} floats, got shape {np.shape(vector)}")
    return v


@dataclass(frozen=True)
class ServoCommand:
    """What the physics-rate servo needs of one 50 Hz command, and the time it was made.

    The executor stores it as one flat vector (`to_vector`, `from_vector`: the only code that
    knows the layout, `FIELDS`).

    Attributes:
        joint_targets: (29,) the command's PD position targets (plan + feedforward / kp), rad.
        plan_positions: (29,) the plan's joint positions at the command's frame, rad.
        plan_velocities: (29,) the plan's joint velocities there, rad/s (the PD velocity targets).
        feedforward: (29,) the static torques the targets carry, N m.
        pelvis: (13,) the planned pelvis position (3, m), quaternion (4, w x y z), linear and
            angular velocity (3 + 3, world, m/s and rad/s): `AssistCommand.pelvis`.
        time_s: the simulation time the command was made at, s.
    """

    joint_targets: FloatArray
    plan_positions: FloatArray
    plan_velocities: FloatArray
    feedforward: FloatArray
    pelvis: FloatArray
    time_s: float

    FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (
        ("joint_targets", g1.NUM_JOINTS),
        ("plan_positions", g1.NUM_JOINTS),
        ("plan_velocities", g1.NUM_JOINTS),
        ("feedforward", g1.NUM_JOINTS),
        ("pelvis", 13),
        ("time_s", 1),
    )
    """Each field's name and number of floats, in the order of the flat vector."""
    SLICES: ClassVar[dict[str, slice]] = _layout(FIELDS)
    """Each field's slice in the flat vector."""
    SIZE: ClassVar[int] = sum(size for _, size in FIELDS)
    """Length of the flat vector (130)."""

    @staticmethod
    def from_command(command: AssistCommand, time_s: float) -> ServoCommand:
        """The servo's part of ``command``, made at ``time_s`` (the plan positions are ``targets - feedforward / kp``)."""
        return ServoCommand(
            joint_targets=np.asarray(command.joint_targets, dtype=np.float64),
            plan_positions=command.joint_targets - command.feedforward / g1.KP,
            plan_velocities=np.asarray(command.joint_velocities, dtype=np.float64),
            feedforward=np.asarray(command.feedforward, dtype=np.float64),
            pelvis=np.asarray(command.pelvis, dtype=np.float64),
            time_s=float(time_s),
        )

    def to_vector(self) -> FloatArray:
        """(130,) the flat form, fields in `FIELDS` order."""
        return np.concatenate(
            [self.joint_targets, self.plan_positions, self.plan_velocities, self.feedforward, self.pelvis, [self.time_s]]
        )

    @classmethod
    def from_vector(cls, vector: FloatArray) -> ServoCommand:
        """The command in a flat (130,) vector (`to_vector`'s inverse); `ValueError` on another size."""
        v = _flat(vector, cls.SIZE, cls.__name__)
        s = cls.SLICES
        return cls(
            joint_targets=v[s["joint_targets"]],
            plan_positions=v[s["plan_positions"]],
            plan_velocities=v[s["plan_velocities"]],
            feedforward=v[s["feedforward"]],
            pelvis=v[s["pelvis"]],
            time_s=float(v[s["time_s"]][0]),
        )


@dataclass(frozen=True)
class AssistWrench:
    """The assist at one physics step (world frame).

    Attributes:
        force: (3,) on the pelvis, N.
        torque: (3,) the whole assist torque (the couple's plus the yaw torque), N m.
        couple_force: (3,) the couple's force on the torso (its opposite acts on the pelvis), N.
        yaw_torque: (3,) the torque on the pelvis about the pelvis-to-torso axis, N m.
    """

    force: FloatArray
    torque: FloatArray
    couple_force: FloatArray
    yaw_torque: FloatArray


@dataclass(frozen=True)
class AssistOutput:
    """The executor's ``assist`` output at one physics step: the wrench it applies and the impulses so far.

    Stored as one flat vector (`to_vector`, `from_vector`: the only code that knows the layout,
    `FIELDS`).

    Attributes:
        force: (3,) the assist force on the pelvis, world, N.
        torque: (3,) the whole assist torque (couple plus yaw torque), world, N m.
        force_impulse: the sum over the physics steps so far of the force's norm times the step, N s.
        torque_impulse: the same for the torque's norm, N m s.
        couple_force: (3,) the couple's force on the torso (its opposite acts on the pelvis), world, N.
        yaw_torque: (3,) the torque on the pelvis about the pelvis-to-torso axis, world, N m.
    """

    force: FloatArray
    torque: FloatArray
    force_impulse: float
    torque_impulse: float
    couple_force: FloatArray
    yaw_torque: FloatArray

    FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (
        ("force", 3),
        ("torque", 3),
        ("force_impulse", 1),
        ("torque_impulse", 1),
        ("couple_force", 3),
        ("yaw_torque", 3),
    )
    """Each field's name and number of floats, in the order of the flat vector."""
    SLICES: ClassVar[dict[str, slice]] = _layout(FIELDS)
    """Each field's slice in the flat vector."""
    SIZE: ClassVar[int] = sum(size for _, size in FIELDS)
    """Length of the flat vector (14)."""

    @staticmethod
    def zero(force_impulse: float = 0.0, torque_impulse: float = 0.0) -> AssistOutput:
        """No wrench, with the given impulses so far."""
        return AssistOutput(np.zeros(3), np.zeros(3), float(force_impulse), float(torque_impulse), np.zeros(3), np.zeros(3))

    def to_vector(self) -> FloatArray:
        """(14,) the flat form, fields in `FIELDS` order."""
        return np.concatenate(
            (self.force, self.torque, (self.force_impulse, self.torque_impulse), self.couple_force, self.yaw_torque)
        )

    @classmethod
    def from_vector(cls, vector: FloatArray) -> AssistOutput:
        """The output in a flat (14,) vector (`to_vector`'s inverse); `ValueError` on another size."""
        v = _flat(vector, cls.SIZE, cls.__name__)
        s = cls.SLICES
        return cls(
            force=v[s["force"]],
            torque=v[s["torque"]],
            force_impulse=float(v[s["force_impulse"]][0]),
            torque_impulse=float(v[s["torque_impulse"]][0]),
            couple_force=v[s["couple_force"]],
            yaw_torque=v[s["yaw_torque"]],
        )

    def body_wrenches(self) -> FloatArray:
        """(2, 6) the spatial forces to apply at the pelvis's and the torso's origins (rows), world frame.

        Each row is (torque (3), force (3)), Drake's `SpatialForce` order. On the pelvis: the yaw
        torque, and the force less the couple's force; on the torso: the couple's force alone.
        The couple's two forces, equal and opposite, add the couple's torque ``r x couple``.
        """
        out = np.zeros((2, 6))
        out[0, :3] = self.yaw_torque
        out[0, 3:] = self.force - self.couple_force
        out[1, 3:] = self.couple_force
        return out


def joint_servo_targets(command: ServoCommand, elapsed_s: float, joint_positions: FloatArray, gains: AssistGains) -> FloatArray:
    """(29,) PD position targets now: the plan moved on by ``elapsed_s``, the feedforward, the extra stiffness.

    Args:
        command: the servo's command (`ServoCommand.from_command` of an `AssistCommand`).
        elapsed_s: time since the command was made, s.
        joint_positions: (29,) measured, rad.
        gains: gains (``stiffness_scale``, ``arm_stiffness_scale``).
    """
    q_plan = command.plan_positions + command.plan_velocities * elapsed_s
    return q_plan + command.feedforward / g1.KP + gains.stiffness(q_plan - joint_positions)


def pelvis_wrench(
    target: FloatArray,
    elapsed_s: float,
    position: FloatArray,
    quaternion: FloatArray,
    linear_velocity: FloatArray,
    angular_velocity: FloatArray,
    torso_position: FloatArray,
    gains: AssistGains,
) -> AssistWrench:
    """The clipped spring-damper assist toward the planned pelvis pose (see `AssistGains`).

    With ``e`` the rotation vector from the pelvis's orientation to the target's (world frame,
    `oc_drake.spatial.rotation_error`) plus the target's angular velocity times ``elapsed_s``, and
    ``a`` the unit pelvis-to-torso axis: the force is ``kp_force (p* - p) + kd_force (v* - v)``
    clipped to ``max_force``; the tilt torque is ``kp_tilt e + kd_tilt (w* - w)`` less its part
    along ``a``; the yaw torque is the part along ``a`` of ``kp_yaw e + kd_yaw (w* - w)``; their
    sum is clipped to ``max_torque`` (both scaled alike); the couple's force ``c`` on the torso
    is the one with ``r x c = tilt`` and ``c . r = 0`` (``r`` from the pelvis to the torso).

    Args:
        target: (13,) `AssistCommand.pelvis`, set ``elapsed_s`` ago (the target moves on at
            its planned velocity in between).
        elapsed_s: time since the target was set, s.
        position: (3,) the pelvis now, world, m.
        quaternion: (4,) its orientation (w, x, y, z), unit.
        linear_velocity: (3,) world, m/s.
        angular_velocity: (3,) world, rad/s.
        torso_position: (3,) the torso link's origin now, world, m (where the couple's force acts).
        gains: gains and bounds.
    """
    # In Python floats: on 3-vectors numpy's per-call cost dominates (this runs at the physics rate).
    g = gains
    e = float(elapsed_s)
    px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz = np.asarray(target, dtype=np.float64).tolist()
    x0, x1, x2 = np.asarray(position, dtype=np.float64).tolist()
    v0, v1, v2 = np.asarray(linear_velocity, dtype=np.float64).tolist()
    w0, w1, w2 = np.asarray(angular_velocity, dtype=np.float64).tolist()
    t0, t1, t2 = np.asarray(torso_position, dtype=np.float64).tolist()
    force = np.array(
        [
            g.kp_force * (px + vx * e - x0) + g.kd_force * (vx - v0),
            g.kp_force * (py + vy * e - x1) + g.kd_force * (vy - v1),
            g.kp_force * (pz + vz * e - x2) + g.kd_force * (vz - v2),
        ]
    )
    q0, q1, q2, q3 = np.asarray(quaternion, dtype=np.float64).tolist()
    r0, r1, r2 = rotation_vector_between(
        list(quat_to_rotation_entries(qw, qx, qy, qz)), list(quat_to_rotation_entries(q0, q1, q2, q3))
    )
    err = (r0 + wx * e, r1 + wy * e, r2 + wz * e)
    rate = (wx - w0, wy - w1, wz - w2)
    r = (t0 - x0, t1 - x1, t2 - x2)
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    length = max(sqrt(rr), 1e-9)
    axis = (r[0] / length, r[1] / length, r[2] / length)
    tilt = [g.kp_tilt * err[i] + g.kd_tilt * rate[i] for i in range(3)]
    along = tilt[0] * axis[0] + tilt[1] * axis[1] + tilt[2] * axis[2]
    tilt = [tilt[i] - along * axis[i] for i in range(3)]
    yaw = [g.kp_yaw * err[i] + g.kd_yaw * rate[i] for i in range(3)]
    along = yaw[0] * axis[0] + yaw[1] * axis[1] + yaw[2] * axis[2]
    yaw = [along * axis[i] for i in range(3)]
    total = [tilt[i] + yaw[i] for i in range(3)]
    n = sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2])
    if n > g.max_torque:
        k = g.max_torque / n
        tilt, yaw, total = [v * k for v in tilt], [v * k for v in yaw], [v * k for v in total]
    d = max(rr, 1e-9)
    couple = np.array(
        [(tilt[1] * r[2] - tilt[2] * r[1]) / d, (tilt[2] * r[0] - tilt[0] * r[2]) / d, (tilt[0] * r[1] - tilt[1] * r[0]) / d]
    )  # r x couple = tilt
    return AssistWrench(_clip_norm(force, g.max_force), np.array(total), couple, np.array(yaw))


def servo_step(
    command: ServoCommand | None,
    now_s: float,
    robot_state: RobotState,
    torso_position: FloatArray,
    previous: AssistOutput,
    gains: AssistGains,
    scale: float = 1.0,
    time_step_s: float = PHYSICS_TIME_STEP_S,
) -> tuple[FloatArray | None, AssistOutput]:
    """One physics-rate step of the assisted executor's servo: the PD desired state and the assist.

    The impulses add the norms of ``previous``'s force and torque times ``time_step_s``: that
    wrench was held for the physics step now ending. Before the first command (``command`` is
    ``None``) there is nothing to track: no desired state (the caller keeps the one it holds)
    and no wrench, the impulses carried over.

    Args:
        command: the last 50 Hz command, or ``None`` before the first.
        now_s: the time now, s (the command's targets move on at the plan's velocities since ``command.time_s``).
        robot_state: the G1's measured state (one robot, no batch axis).
        torso_position: (3,) the torso link's origin now, world, m.
        previous: the assist output of the step now ending.
        gains: gains and bounds.
        scale: multiplies the whole pelvis wrench (force, couple, yaw torque) after its bounds:
            the assist curriculum's factor (1: the full assist, 0: none). The impulses count the
            scaled wrench, the one applied. At 1 the result is the unscaled wrench, bit for bit.
        time_step_s: the physics step, s.

    Returns:
        ``(desired_state, assist)``: the (58,) PD desired state (`joint_servo_targets`, then the
        plan's joint velocities), ``None`` before the first command; the new `AssistOutput`.
    """
    if not (np.isfinite(scale) and scale >= 0.0):
        raise ValueError(f"servo_step: scale must be finite and >= 0, got {scale!r}")
    f0, f1, f2 = previous.force.tolist()
    m0, m1, m2 = previous.torque.tolist()
    force_impulse = previous.force_impulse + sqrt(f0 * f0 + f1 * f1 + f2 * f2) * time_step_s
    torque_impulse = previous.torque_impulse + sqrt(m0 * m0 + m1 * m1 + m2 * m2) * time_step_s
    if command is None:
        return None, AssistOutput.zero(force_impulse, torque_impulse)
    elapsed = now_s - command.time_s
    desired = np.empty(2 * g1.NUM_JOINTS)
    desired[: g1.NUM_JOINTS] = joint_servo_targets(command, elapsed, robot_state.joint_positions, gains)
    desired[g1.NUM_JOINTS :] = command.plan_velocities
    w = pelvis_wrench(
        command.pelvis,
        elapsed,
        robot_state.base_position,
        robot_state.base_quaternion,
        robot_state.base_linear_velocity,
        robot_state.base_angular_velocity,
        torso_position,
        gains,
    )
    s = float(scale)
    return desired, AssistOutput(w.force * s, w.torque * s, force_impulse, torque_impulse, w.couple_force * s, w.yaw_torque * s)
