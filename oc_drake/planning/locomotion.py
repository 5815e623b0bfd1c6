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
from oc_drake.statics import center_of_mass_of, mass_model

FloatArray = NDArray[np.float64]

STANDING_ANKLE_HEIGHT: float = -g1.SOLE_Z
"""Height of the ankle-roll origin above the floor when the sole lies flat on it, m."""
SWING_DURATION_S: float = 0.3
"""Minimum duration of a swing phase, s (ruckig may make it longer)."""
LAND_DURATION_S: float = 0.15
"""Minimum duration of a land phase, s."""
SHIFT_DURATION_S: float = 0.4
"""Minimum duration of a weight-shift phase (`StepLimits.weight_shift`), s."""
SHIFT_KEYFRAMES: int = 2
"""Keyframes per weight shift (at least; ``substeps`` when more): the pelvis moves about 0.3 m in one, and between
keyframes `build_reference` interpolates the joints linearly, so the planted feet drift (about 25 mm with one keyframe,
about 6 mm with two)."""
MAX_POSITION_RESIDUAL_M: float = 5e-3
"""A leg solve that misses its foot target by more than this fails the walk, m."""
MAX_ROTATION_RESIDUAL_RAD: float = 0.02
"""A leg solve that misses its foot orientation by more than this fails the walk, rad."""

TURN_FIRST_MIN_DISTANCE_M: float = 0.05
"""Goals closer than this are reached without turning toward them first, m."""
TURN_FIRST_MIN_ANGLE_RAD: float = 0.5
"""Turn toward the path first only when it leaves the heading by more than this, rad."""
LONG_WALK_M: float = 1.0
"""A walk longer than this turns toward its path when it leaves the heading by more than `LONG_WALK_TURN_ANGLE_RAD`, m.

Measured in the assisted loop (carry-box evals, seeds 7001 and 8001): three 3 to 4 m walks 0.32 to 0.41 rad off the
heading fell. The torso kept up along the floor (within 3 cm) but sank and pitched forward step by step (in seed 7001
episode 8, 0.27 m under its target and pitched 0.9 rad after 22 s). With the turn first, the same episodes walk to the
box and succeed."""
LONG_WALK_TURN_ANGLE_RAD: float = 0.15
"""See `LONG_WALK_M`, rad."""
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
        weight_shift: how far the whole-body centre of mass moves toward the stance sole's centre
            before the swing foot lifts, as a fraction of the way from the feet's midpoint (in [0, 1]).
            0 (CF-Gen's skills' approach walks): the pelvis rides between the feet, and in single
            support the centre of mass lies about 9 cm outside the stance sole, which no robot can
            hold at the walk's pace without swaying. 1 (the locomotion tasks'
            `oc_drake.planning.walk.LOCOMOTION_STEP_LIMITS`): a quasi-static walk, a weight-shift
            phase before each swing puts the centre of mass over the stance sole and keeps it there
            through the swing, as far as the legs reach (see `walk_phases`).
    """

    max_step_length: float = 0.25
    max_lateral: float = 0.10
    max_turn: float = 0.35
    stance_width: float = field(default_factory=nominal_stance_width)
    step_height: float = 0.06
    weight_shift: float = 0.0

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
            if f.name == "weight_shift":
                if not (isinstance(value, int | float) and not isinstance(value, bool) and 0.0 <= value <= 1.0):
                    raise ValueError(f"weight_shift: must be a number in [0, 1], got {value!r}")
                continue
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
    its direction leaves the start heading by more than `TURN_FIRST_MIN_ANGLE_RAD` (by more than
    `LONG_WALK_TURN_ANGLE_RAD` on a walk longer than `LONG_WALK_M`) and it is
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
        threshold = LONG_WALK_TURN_ANGLE_RAD if distance > LONG_WALK_M else TURN_FIRST_MIN_ANGLE_RAD
        if abs(wrap_angle(path_yaw - start.yaw)) > threshold:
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


SOLE_CENTRE_IN_FOOT: FloatArray = sole_points_in_foot().mean(axis=0) * np.array([1.0, 1.0, 0.0])
"""The centre of the sole's contact corners in the ankle-roll frame (x, y; z zero), m: where a weight shift puts the centre of mass."""
COM_ITERATIONS: int = 3
"""Pelvis corrections that bring the centre of mass over its target in a weight shift (each moves the pelvis by the miss)."""
LANDING_SHIFT_FRACTIONS: tuple[float, ...] = tuple(k / 10 for k in range(11))
"""With a weight shift, the land keyframe's pelvis lies this fraction of the way from over the stance
foot to the dynamic walk's place (between the stance foot and the target): the first at which both legs
reach (a long or wide step may not reach from over the stance foot)."""


def _with_nominal_leg(q: FloatArray, side: str) -> FloatArray:
    """``q`` with the six joints of the ``side`` leg at the knees-bent nominal pose."""
    out = np.array(q, dtype=np.float64)
    nominal = g1.NOMINAL_POSES["knees_bent"]
    for j, joint in enumerate(g1.JOINT_NAMES):
        if joint.startswith(f"{side}_") and ("hip" in joint or "knee" in joint or "ankle" in joint):
            out[j] = nominal[j]
    return out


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

    With ``limits.weight_shift`` above 0 (the quasi-static walk) each footstep starts with a third
    phase, and the pelvis places change:

    - shift (first, in `SHIFT_KEYFRAMES` keyframes): both feet down, the pelvis moved so that the whole-body centre of mass lies
      ``weight_shift`` of the way from the feet's midpoint to the stance sole's centre
      (`SOLE_CENTRE_IN_FOOT`; `COM_ITERATIONS` corrections of the pelvis by the centre of mass's miss);
      at least `SHIFT_DURATION_S`. Where the legs cannot reach that place (long or wide steps from
      the knees-bent height), the largest reachable fraction of it along `LANDING_SHIFT_FRACTIONS`.
    - swing: the centre of mass over the same target, with the swing foot at its apex.
    - land: the pelvis where the swing left it, or, where a leg cannot reach from there, the first
      place along `LANDING_SHIFT_FRACTIONS` toward the dynamic walk's land place that it reaches.
    - after the last footstep a settle phase brings the pelvis back between the feet.

    A leg solve that misses from the previous keyframe's joints is tried once more from the
    knees-bent leg (a weight shift moves the pelvis about 12 cm between keyframes).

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
                # Gauss-Newton from a guess far from the answer (a weight shift moves the pelvis 12 cm) may stall:
                # once more from the nominal leg.
                sol = solve_leg(side, position, quaternion, feet_p[k], feet_R[k], _with_nominal_leg(q_new, side))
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

    def keyframe_with(
        side: int, p: FloatArray, R: FloatArray, xy: FloatArray, yaw: float, q_guess: FloatArray, index: int
    ) -> Keyframe:
        """`keyframe` with foot ``side`` moved to (p, R) for the one solve."""
        saved = feet_p[side], feet_R[side]
        feet_p[side], feet_R[side] = p, R
        try:
            return keyframe(xy, yaw, q_guess, index, "land")
        finally:
            feet_p[side], feet_R[side] = saved

    def com_over(
        target: FloatArray, side: int, p: FloatArray, R: FloatArray, yaw: float, q_guess: FloatArray, index: int
    ) -> FloatArray:
        """The pelvis place at which the whole-body centre of mass lies over ``target`` (x, y), foot ``side`` at (p, R)."""
        xy = np.array(target, dtype=np.float64)
        for _ in range(COM_ITERATIONS):
            kf = keyframe_with(side, p, R, xy, yaw, q_guess, index)
            com = center_of_mass_of(mass_model().pose(kf.pelvis_position, kf.pelvis_quaternion, kf.joint_positions))
            xy = xy + (target - com[:2])
        keyframe_with(side, p, R, xy, yaw, q_guess, index)
        return xy

    def shifted(index: int, swing: int, p: FloatArray, R: FloatArray, yaw: float, q_guess: FloatArray) -> FloatArray:
        """The pelvis place that puts the centre of mass `StepLimits.weight_shift` of the way over the stance sole."""
        stance = 1 - swing
        centre = 0.5 * (feet_p[0][:2] + feet_p[1][:2])
        sole = (feet_p[stance] + feet_R[stance] @ SOLE_CENTRE_IN_FOOT)[:2]
        error: PlanningError | None = None
        for fraction in LANDING_SHIFT_FRACTIONS[::-1]:
            try:
                return com_over(centre + shift * fraction * (sole - centre), swing, p, R, yaw, q_guess, index)
            except PlanningError as e:
                error = e
        assert error is not None
        raise error

    def reachable_landing(
        index: int,
        swing: int,
        p: FloatArray,
        R: FloatArray,
        yaw: float,
        q_guess: FloatArray,
        over: FloatArray,
        between: FloatArray,
    ) -> FloatArray:
        """The land keyframe's pelvis place: from ``over`` (the swing's) toward ``between`` (the dynamic walk's), the first reached."""
        error: PlanningError | None = None
        for fraction in LANDING_SHIFT_FRACTIONS:
            xy = over + fraction * (between - over)
            try:
                keyframe_with(swing, p, R, xy, yaw, q_guess, index)
            except PlanningError as e:
                error = e
                continue
            return xy
        assert error is not None
        raise error

    phases: list[Phase] = []
    pelvis_xy = np.array(start.pelvis_position[:2], dtype=np.float64)
    pelvis_yaw = yaw_start
    q_prev = q
    shift = float(limits.weight_shift)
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
        segments = [
            ("swing", apex_xy, apex_yaw, apex_p, apex_R, swing_contacts, SWING_DURATION_S),
            ("land", land_xy, land_yaw, target_p, target_R, land_contacts, LAND_DURATION_S),
        ]
        if shift > 0.0:
            # First over the stance foot with both feet down; through the swing and the landing the pelvis
            # places are chosen when their turn comes, from the keyframe solved before.
            segments.insert(0, ("shift", pelvis_xy, pelvis_yaw, feet_p[swing], feet_R[swing], land_contacts, SHIFT_DURATION_S))
        for what, dynamic_xy, yaw1, p1, R1, contacts, duration in segments:
            xy0, yaw0, p0, R0 = pelvis_xy, pelvis_yaw, feet_p[swing], feet_R[swing]
            if shift == 0.0:
                xy1 = dynamic_xy
            elif what != "land":
                xy1 = shifted(i, swing, p1, R1, yaw1, q_prev)
            else:
                xy1 = reachable_landing(i, swing, p1, R1, yaw1, q_prev, xy0, land_xy)
            n = max(substeps, SHIFT_KEYFRAMES) if what == "shift" else substeps
            for k in range(1, n + 1):
                a = k / n
                feet_p[swing] = p0 + a * (p1 - p0)
                feet_R[swing] = R1 if k == n else _interpolate_rotation(R0, R1, a)
                xy = xy0 + a * (xy1 - xy0)
                yaw = yaw0 + a * float(wrap_angle(yaw1 - yaw0))
                kf = keyframe(xy, yaw, q_prev, i, what)
                phases.append(Phase(name, kf, contacts, duration / n))
                q_prev = kf.joint_positions
            pelvis_xy, pelvis_yaw = xy1, yaw1
    if shift > 0.0 and steps:
        # Back between the feet, at the goal stance.
        centre = 0.5 * (feet_p[0][:2] + feet_p[1][:2])
        both = (hand_contacts[0], hand_contacts[1], True, True)
        kf = keyframe(centre, pelvis_yaw, q_prev, len(steps) - 1, "settle")
        phases.append(Phase(name, kf, both, SHIFT_DURATION_S))
    return phases
