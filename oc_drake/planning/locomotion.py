"""CF-Gen locomotion: footstep plans and the swing and land phases that walk them (pure numpy).

A walk from one `Stance` to another is planned in three parts: turn in place toward the
path (only when the path leaves the current heading by more than about 0.5 rad, and is not a
short side step), walk along the straight line with evenly spaced steps so that the last one
lands exactly at the goal stance, then turn in place to the goal heading. Every step keeps to
`StepLimits`: a foot lands at most ``max_step_length`` ahead of the other foot, the stance
shifts sideways at most ``max_lateral`` per step, and no foot turns by more than ``max_turn``
per step, relative to its previous heading or to the other foot.

`walk_phases` turns the footsteps into keyframes for `oc_drake.reference.build_reference`:
per footstep a swing phase (the swing foot at the midpoint of its path, raised by
``step_height``) and a land phase (the foot flat at its target). The pelvis rides between the
feet; both legs are solved with `oc_drake.planning.legs.solve_leg` in every keyframe, so the
stance foot stays where it is in the world.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.errors import PlanningError
from oc_drake.kinematics import sole_points_in_foot
from oc_drake.models import g1
from oc_drake.planning.legs import SIDES, foot_pose, solve_leg
from oc_drake.reference import Keyframe, Phase
from oc_drake.spatial import (
    axis_angle_to_rotation,
    quat_conjugate,
    quat_multiply,
    quat_to_rotation,
    rotation_log,
    wrap_angle,
    yaw_of_rotation,
    yaw_quaternion,
    yaw_rotation,
)

FloatArray = NDArray[np.float64]

STANDING_ANKLE_HEIGHT: float = -g1.SOLE_Z
"""Height of the ankle-roll origin above the floor when the sole lies flat on it, m."""
SWING_DURATION_S: float = 0.3
"""Minimum duration of a swing phase, s (ruckig may make it longer)."""
LAND_DURATION_S: float = 0.15
"""Minimum duration of a land phase, s."""
MAX_POSITION_RESIDUAL_M: float = 5e-3
"""A leg solve that misses its foot target by more than this fails the walk, m."""
MAX_ROTATION_RESIDUAL_RAD: float = 0.02
"""A leg solve that misses its foot orientation by more than this fails the walk, rad."""

TURN_FIRST_MIN_DISTANCE_M: float = 0.05
"""Goals closer than this are reached without turning toward them first, m."""
TURN_FIRST_MIN_ANGLE_RAD: float = 0.5
"""Turn toward the path first only when it leaves the heading by more than this, rad."""
SIDE_STEP_MAX_OFFSET_M: float = 0.3
"""Goals within this forward and lateral offset and with a matching heading are side-stepped, m."""
MAX_WALK_DISTANCE_M: float = 30.0
"""The longest walk planned, m: the diagonal of the +-10 m floor is 28.3 m. A longer one is refused up front."""

_EPS = 1e-9


@functools.cache
def nominal_stance_width() -> float:
    """Distance between the two ankle-roll origins in the knees-bent nominal pose (by FK), m (about 0.237)."""
    q = g1.NOMINAL_POSES["knees_bent"]
    p_left, _ = foot_pose("left", np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), q)
    p_right, _ = foot_pose("right", np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), q)
    return float(np.linalg.norm(p_left - p_right))


@dataclass(frozen=True)
class StepLimits:
    """Limits of one walking step.

    Attributes:
        max_step_length: how far a foot may land ahead of (or behind) the other foot along the heading, m.
        max_lateral: how far the stance may shift sideways per step, m (below ``stance_width``).
        max_turn: how far a foot may turn per step, relative to its previous heading and to the other foot, rad.
        stance_width: the nominal distance between the two ankle-roll origins, m.
        step_height: swing apex height of the ankle above its start height, m.
    """

    max_step_length: float = 0.25
    max_lateral: float = 0.10
    max_turn: float = 0.35
    stance_width: float = field(default_factory=nominal_stance_width)
    step_height: float = 0.06

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check every limit.

        Raises:
            ValueError: a field is not a positive finite number (the message names it), or
                ``max_lateral`` is not below ``stance_width`` (the feet could cross).
        """
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{f.name}: must be a positive number, got {value!r}")
        if self.max_lateral >= self.stance_width:
            raise ValueError(f"max_lateral: must be below stance_width ({self.stance_width:.3f} m), got {self.max_lateral!r}")


@dataclass(frozen=True)
class Stance:
    """Where the robot stands: the pelvis position on the floor and its heading.

    Attributes:
        position: (2,) pelvis x, y in the world, m (the midpoint of the feet).
        yaw: heading, rad.
    """

    position: FloatArray
    yaw: float

    def __post_init__(self) -> None:
        position = np.array(self.position, dtype=np.float64)
        if position.shape != (2,) or not np.isfinite(position).all():
            raise ValueError(f"position: expected 2 finite numbers (x, y), got {self.position!r}")
        if not math.isfinite(float(self.yaw)):
            raise ValueError(f"yaw: must be finite, got {self.yaw!r}")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "yaw", float(self.yaw))


@dataclass(frozen=True)
class Footstep:
    """One step: which foot moves and where its ankle-roll frame lands (flat on the floor).

    Attributes:
        side: ``left`` or ``right``.
        position: (3,) world position of the ankle-roll origin, m (z: the standing ankle height).
        yaw: heading of the foot, rad.
    """

    side: str
    position: FloatArray
    yaw: float


def mean_yaw(a: float, b: float) -> float:
    """The heading halfway between ``a`` and ``b`` along the shorter arc, rad."""
    return float(a) + 0.5 * float(wrap_angle(float(b) - float(a)))


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


def foot_place(stance: Stance, side: str, stance_width: float) -> FloatArray:
    """(2,) world x, y of a foot's ankle-roll origin in ``stance``: ``stance_width / 2`` to its side, m."""
    sign = 1.0 if side == "left" else -1.0
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    half = 0.5 * stance_width * sign
    return stance.position + np.array([-s * half, c * half])


def stance_from_feet(p_left: ArrayLike, R_left: ArrayLike, p_right: ArrayLike, R_right: ArrayLike) -> Stance:
    """The stance of two feet: their midpoint and their mean heading.

    Args:
        p_left: (3,) world position of the left ankle-roll origin, m.
        R_left: (3, 3) its world rotation.
        p_right: (3,) world position of the right ankle-roll origin, m.
        R_right: (3, 3) its world rotation.
    """
    mid = 0.5 * (np.asarray(p_left, dtype=np.float64) + np.asarray(p_right, dtype=np.float64))
    return Stance(mid[:2], mean_yaw(float(yaw_of_rotation(R_left)), float(yaw_of_rotation(R_right))))


class _StepList:
    """Footsteps under construction: drops steps that do not move a foot, merges repeats of one foot."""

    def __init__(self, start: Stance, limits: StepLimits, ankle_height: float) -> None:
        self.limits = limits
        self.z = ankle_height
        self.feet = {side: (foot_place(start, side, limits.stance_width), start.yaw) for side in SIDES}
        self.steps: list[Footstep] = []
        self._merge_from_yaw = 0.0  # the heading of the last step's foot before that step

    @property
    def last_side(self) -> str | None:
        return self.steps[-1].side if self.steps else None

    def add(self, side: str, stance: Stance) -> None:
        xy, yaw = foot_place(stance, side, self.limits.stance_width), stance.yaw
        cur_xy, cur_yaw = self.feet[side]
        if float(np.linalg.norm(xy - cur_xy)) < _EPS and abs(wrap_angle(yaw - cur_yaw)) < _EPS:
            return
        step = Footstep(side, np.array([xy[0], xy[1], self.z]), yaw)
        if (
            self.steps
            and self.steps[-1].side == side
            and abs(wrap_angle(yaw - self._merge_from_yaw)) <= self.limits.max_turn + _EPS
        ):
            # The other foot has not moved since: going straight to the later target keeps every
            # limit measured against it, and the foot turns no more than max_turn in all.
            self.steps[-1] = step
        else:
            self.steps.append(step)
            self._merge_from_yaw = cur_yaw
        self.feet[side] = (xy, yaw)

    def turn(self, position: FloatArray, yaw_from: float, yaw_to: float) -> None:
        delta = float(wrap_angle(yaw_to - yaw_from))
        if abs(delta) < _EPS:
            return
        n = max(1, math.ceil(abs(delta) / self.limits.max_turn - 1e-9))
        lead = "left" if delta > 0 else "right"  # the foot on the side of the turn opens it
        for k in range(1, n + 1):
            stance = Stance(position, yaw_from + delta * k / n)
            self.add(lead, stance)
            self.add(_other(lead), stance)

    def walk(self, start: FloatArray, goal: FloatArray, yaw: float) -> None:
        delta = goal - start
        if float(np.linalg.norm(delta)) < _EPS:
            return
        c, s = math.cos(yaw), math.sin(yaw)
        forward, lateral = c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]
        n = max(
            1,
            math.ceil(abs(forward) / self.limits.max_step_length - 1e-9),
            math.ceil(abs(lateral) / self.limits.max_lateral - 1e-9),
        )
        if abs(lateral) > _EPS:
            side = "left" if lateral > 0 else "right"  # the foot on the side of the path leads
        else:
            side = _other(self.last_side) if self.last_side else "left"  # alternate (after a turn: its side)
        for k in range(1, n + 1):
            self.add(side, Stance(start + delta * k / n, yaw))
            side = _other(side)
        self.add(side, Stance(goal, yaw))  # the trailing foot comes alongside


def plan_footsteps(
    start: Stance, goal: Stance, limits: StepLimits | None = None, *, ankle_height: float = STANDING_ANKLE_HEIGHT
) -> list[Footstep]:
    """Footsteps from ``start`` to ``goal``, both feet assumed at their places in ``start``.

    Turn in place toward the path when the goal is farther than `TURN_FIRST_MIN_DISTANCE_M`,
    its direction leaves the start heading by more than `TURN_FIRST_MIN_ANGLE_RAD` and it is
    no short side step (forward and lateral offsets within `SIDE_STEP_MAX_OFFSET_M`, goal yaw
    within `TURN_FIRST_MIN_ANGLE_RAD` of the start yaw). Then walk the straight line in even
    steps (sideways and diagonally when there was no turn), the last one landing exactly at the
    goal stance, turn in place to the goal yaw, and end with both feet at their goal places.

    Args:
        start: the current stance (feet at +-stance_width/2 along its lateral axis).
        goal: the stance to reach.
        limits: step limits (`StepLimits()` by default).
        ankle_height: world z of every footstep, m (the ankle-roll origin of a flat foot on the floor).

    Returns:
        The steps in order; empty when there is nothing to do.

    Raises:
        PlanningError: the walk is longer than `MAX_WALK_DISTANCE_M` (checked before any step is planned).
    """
    limits = limits or StepLimits()
    delta = goal.position - start.position
    distance = float(np.linalg.norm(delta))
    if distance > MAX_WALK_DISTANCE_M:
        raise PlanningError(
            f"walk: {distance:.4g} m from {start.position.tolist()} to {goal.position.tolist()} is longer than the "
            f"{MAX_WALK_DISTANCE_M:g} m a walk may be"
        )
    plan = _StepList(start, limits, ankle_height)
    c, s = math.cos(start.yaw), math.sin(start.yaw)
    forward, lateral = c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]
    side_step = (
        abs(forward) < SIDE_STEP_MAX_OFFSET_M
        and abs(lateral) < SIDE_STEP_MAX_OFFSET_M
        and abs(wrap_angle(goal.yaw - start.yaw)) <= TURN_FIRST_MIN_ANGLE_RAD
    )
    heading = start.yaw
    if distance > TURN_FIRST_MIN_DISTANCE_M and not side_step:
        path_yaw = math.atan2(float(delta[1]), float(delta[0]))
        if abs(wrap_angle(path_yaw - start.yaw)) > TURN_FIRST_MIN_ANGLE_RAD:
            plan.turn(start.position, start.yaw, path_yaw)
            heading = path_yaw
    plan.walk(start.position, goal.position, heading)
    plan.turn(goal.position, heading, goal.yaw)
    # Both feet at their goal places (a safety net: the walk and the turn already end there).
    for side in SIDES:
        plan.add(side, goal)
    return plan.steps


def feet_positions(keyframe: Keyframe) -> tuple[FloatArray, FloatArray]:
    """(3,) world positions of the left and right ankle-roll origins of ``keyframe`` (FK), m."""
    p_left, _ = foot_pose("left", keyframe.pelvis_position, keyframe.pelvis_quaternion, keyframe.joint_positions)
    p_right, _ = foot_pose("right", keyframe.pelvis_position, keyframe.pelvis_quaternion, keyframe.joint_positions)
    return p_left, p_right


def _interpolate_rotation(R_a: FloatArray, R_b: FloatArray, alpha: float) -> FloatArray:
    """The rotation a fraction ``alpha`` of the way from ``R_a`` to ``R_b`` (shortest path)."""
    v = rotation_log(R_a.T @ R_b)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return R_b.copy() if alpha >= 1.0 else R_a.copy()
    return R_a @ axis_angle_to_rotation(v / angle, alpha * angle)


def walk_phases(
    start: Keyframe,
    start_feet: tuple[FloatArray, FloatArray],
    goal: Stance,
    *,
    limits: StepLimits | None = None,
    carried: Sequence[bool] = (),
    hand_contacts: tuple[bool, bool] = (False, False),
    name: str = "approach",
    substeps: int = 1,
) -> list[Phase]:
    """The swing and land phases that walk from ``start`` to the ``goal`` stance.

    Per footstep (from `plan_footsteps`, starting at the stance of ``start_feet``):

    - swing: the swing foot at the midpoint of its start and target, raised by
      ``step_height``, its rotation halfway; the pelvis halfway to its next place; the swing
      foot's contact flag off; at least `SWING_DURATION_S`.
    - land: the swing foot at its target, flat; the pelvis at the midpoint of the stance foot
      and the target, heading the mean of the feet's headings; both foot flags on; at least
      `LAND_DURATION_S`.

    The pelvis keeps the height and tilt (pitch, roll) of ``start``; the waist and arms keep
    their joint positions. Both legs are solved in every keyframe: the stance foot stays
    where it is. Footsteps land at the height of a flat foot on the floor under the lowest
    sole corner of ``start``. Carried objects move rigidly with the pelvis; the others stay.

    Args:
        start: the keyframe the walk starts from.
        start_feet: (3,) world positions of the left and right ankle-roll origins in ``start``, m.
        goal: the stance to reach.
        limits: step limits (`StepLimits()` by default).
        carried: per object of ``start.object_poses`` (M of them): moves with the pelvis; empty
            means none does.
        hand_contacts: the left and right hand contact flags held through the walk.
        name: the label of every phase.
        substeps: keyframes per swing and per land phase (each a phase of its own, with that
            share of the minimum duration), at even fractions of the keyframe path, every one
            solved by IK. `build_reference` interpolates the joints linearly between keyframes,
            so the stance foot (exact at every keyframe) drifts between them: up to about 3 mm
            per step with 1 (0.25 m steps), 1 mm with 2, 0.5 mm with 3; each phase is rest to
            rest, so every extra keyframe makes the walk slower (docs/planning.md).

    Returns:
        ``2 * substeps`` phases per footstep, in order (empty when the robot already stands at ``goal``).

    Raises:
        ValueError: ``start_feet``, ``carried``, ``hand_contacts`` or ``substeps`` is malformed.
        PlanningError: a leg cannot reach its foot target (the message names the phase, the
            footstep index and the residual).
    """
    limits = limits or StepLimits()
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps: must be a positive integer, got {substeps!r}")
    if len(hand_contacts) != 2:
        raise ValueError(f"hand_contacts: expected 2 flags (left, right), got {hand_contacts!r}")
    feet_p = [np.array(p, dtype=np.float64) for p in start_feet]
    if len(feet_p) != 2 or any(p.shape != (3,) for p in feet_p):
        raise ValueError(f"start_feet: expected two (3,) positions (left, right), got {start_feet!r}")
    m = len(start.object_poses)
    carry = [bool(c) for c in carried] if len(carried) else [False] * m
    if len(carry) != m:
        raise ValueError(f"carried: expected {m} flags (one per object), got {len(carry)}")
    q = np.array(start.joint_positions, dtype=np.float64)
    feet_R = [foot_pose(side, start.pelvis_position, start.pelvis_quaternion, q)[1] for side in SIDES]
    floor = min(float((p[2] + (R @ sole_points_in_foot().T)[2]).min()) for p, R in zip(feet_p, feet_R, strict=True))
    steps = plan_footsteps(
        stance_from_feet(feet_p[0], feet_R[0], feet_p[1], feet_R[1]), goal, limits, ankle_height=floor - g1.SOLE_Z
    )

    quat_start = np.asarray(start.pelvis_quaternion, dtype=np.float64)
    quat_start = quat_start / np.linalg.norm(quat_start)
    R_start = quat_to_rotation(quat_start)
    yaw_start = float(yaw_of_rotation(R_start))
    tilt = quat_multiply(yaw_quaternion(-yaw_start), quat_start)  # pitch and roll, kept through the walk
    height = float(start.pelvis_position[2])
    # Carried objects: their pose in the start pelvis frame, (position, quaternion).
    objects_start = np.array(start.object_poses, dtype=np.float64).reshape(m, 7)
    p_PO = (objects_start[:, :3] - start.pelvis_position) @ R_start
    q_PO = quat_multiply(quat_conjugate(quat_start), objects_start[:, 3:])

    def keyframe(xy: FloatArray, yaw: float, q_guess: FloatArray, index: int, what: str) -> Keyframe:
        position = np.array([xy[0], xy[1], height])
        quaternion = quat_multiply(yaw_quaternion(yaw), tilt)
        q_new = q_guess
        for k, side in enumerate(SIDES):
            sol = solve_leg(side, position, quaternion, feet_p[k], feet_R[k], q_new)
            if sol.position_error_m > MAX_POSITION_RESIDUAL_M or sol.rotation_error_rad > MAX_ROTATION_RESIDUAL_RAD:
                raise PlanningError(
                    f"{name}: footstep {index} ({steps[index].side} foot, {what} keyframe): the {side} leg cannot reach its"
                    f" foot target, residual {sol.position_error_m * 1e3:.1f} mm / {sol.rotation_error_rad:.3f} rad"
                )
            q_new = sol.q
        objects = objects_start.copy()
        if any(carry):
            moved = np.array(carry)
            objects[moved, :3] = position + p_PO[moved] @ quat_to_rotation(quaternion).T
            objects[moved, 3:] = quat_multiply(quaternion, q_PO[moved])
        return Keyframe(position, quaternion, q_new, objects)

    phases: list[Phase] = []
    pelvis_xy = np.array(start.pelvis_position[:2], dtype=np.float64)
    pelvis_yaw = yaw_start
    q_prev = q
    for i, step in enumerate(steps):
        swing = SIDES.index(step.side)
        stance = 1 - swing
        target_p = np.array(step.position, dtype=np.float64)
        target_R = yaw_rotation(step.yaw)
        land_xy = 0.5 * (feet_p[stance][:2] + target_p[:2])
        land_yaw = mean_yaw(float(yaw_of_rotation(feet_R[stance])), step.yaw)
        apex_p = 0.5 * (feet_p[swing] + target_p) + np.array([0.0, 0.0, limits.step_height])
        apex_R = _interpolate_rotation(feet_R[swing], target_R, 0.5)
        apex_xy, apex_yaw = 0.5 * (pelvis_xy + land_xy), mean_yaw(pelvis_yaw, land_yaw)
        flags = [True, True]
        flags[swing] = False
        swing_contacts = (hand_contacts[0], hand_contacts[1], flags[0], flags[1])
        land_contacts = (hand_contacts[0], hand_contacts[1], True, True)
        for what, xy1, yaw1, p1, R1, contacts, duration in (
            ("swing", apex_xy, apex_yaw, apex_p, apex_R, swing_contacts, SWING_DURATION_S),
            ("land", land_xy, land_yaw, target_p, target_R, land_contacts, LAND_DURATION_S),
        ):
            xy0, yaw0, p0, R0 = pelvis_xy, pelvis_yaw, feet_p[swing], feet_R[swing]
            for k in range(1, substeps + 1):
                a = k / substeps
                feet_p[swing] = p0 + a * (p1 - p0)
                feet_R[swing] = R1 if k == substeps else _interpolate_rotation(R0, R1, a)
                xy = xy0 + a * (xy1 - xy0)
                yaw = yaw0 + a * float(wrap_angle(yaw1 - yaw0))
                kf = keyframe(xy, yaw, q_prev, i, what)
                phases.append(Phase(name, kf, contacts, duration / substeps))
                q_prev = kf.joint_positions
            pelvis_xy, pelvis_yaw = xy1, yaw1
    return phases
