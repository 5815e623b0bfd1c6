"""`Reference`: a dense kinematic segment at 50 Hz, built from keyframes and phases.

A reference holds, per control tick, the pelvis pose, the 29 joint positions, the 4 contact
flags, the predicted pose of every object the plan moves, and phase and stage labels. World
poses of the tracked bodies (torso, rubber hands, ankle-roll links) are computed once, by
batched forward kinematics, when the segment is built; the 50 Hz path only indexes them.

Shape and timing of a phase (from a start keyframe to an end keyframe):

- Shape, as in the paper: LERP for the pelvis position, the joints and object positions,
  SLERP (shortest path, constant angular rate in the path parameter) for the pelvis and
  object rotations. Every degree of freedom moves along a straight line in a common path
  parameter ``alpha`` from 0 to 1.
- Timing, by ruckig: ``alpha(t)`` is the time-optimal, jerk-limited rest-to-rest profile for
  the straight-line move under every DoF's velocity, acceleration and jerk limits (a DoF that
  moves ``d`` with limit ``v`` bounds ``alpha' <= v / |d|``, and so on). The phase therefore
  never exceeds a limit, and its duration is the smallest whole number of ticks that
  allows it: no fixed guesses. `TimeScaling.LINEAR` keeps ruckig's duration but the paper's
  ``alpha = t / T`` (constant speed, velocity limits only).
"""

from __future__ import annotations

import atexit
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from ruckig import InputParameter, Result, Ruckig, Trajectory

from oc_drake.errors import InvalidReferenceError
from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.spatial import quat_multiply, quat_to_rotation, rotation_angle, slerp
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MotionLimits:
    """Per-DoF limits that time a phase.

    Attributes:
        pelvis_velocity: m/s, per axis.
        pelvis_acceleration: m/s^2.
        pelvis_jerk: m/s^3.
        pelvis_angular_velocity: rad/s of the pelvis rotation angle.
        pelvis_angular_acceleration: rad/s^2.
        pelvis_angular_jerk: rad/s^3.
        joint_velocity: (29,) rad/s, canonical order.
        joint_acceleration: (29,) rad/s^2.
        joint_jerk: (29,) rad/s^3.
        object_velocity: m/s of a carried object, per axis.
    """

    pelvis_velocity: float = 0.6
    pelvis_acceleration: float = 1.5
    pelvis_jerk: float = 8.0
    pelvis_angular_velocity: float = 1.0
    pelvis_angular_acceleration: float = 3.0
    pelvis_angular_jerk: float = 15.0
    joint_velocity: FloatArray = field(default_factory=lambda: np.full(g1.NUM_JOINTS, 2.0))
    joint_acceleration: FloatArray = field(default_factory=lambda: np.full(g1.NUM_JOINTS, 8.0))
    joint_jerk: FloatArray = field(default_factory=lambda: np.full(g1.NUM_JOINTS, 60.0))
    object_velocity: float = 0.6


class TimeScaling(enum.Enum):
    """How the path parameter runs over a phase's duration."""

    RUCKIG = "ruckig"
    """Time-optimal jerk-limited rest-to-rest profile (the default)."""
    LINEAR = "linear"
    """The paper's ``alpha = t / T`` over ruckig's duration."""


@dataclass(frozen=True)
class Keyframe:
    """A whole-body kinematic state at a phase boundary.

    Attributes:
        pelvis_position: (3,) m, world.
        pelvis_quaternion: (4,) (w, x, y, z).
        joint_positions: (29,) rad, canonical order.
        object_poses: (M, 7) predicted poses (position, quaternion) of the plan's objects.
    """

    pelvis_position: FloatArray
    pelvis_quaternion: FloatArray
    joint_positions: FloatArray
    object_poses: FloatArray = field(default_factory=lambda: np.zeros((0, 7)))


@dataclass(frozen=True)
class Phase:
    """One phase: where it ends, its contact flags, and optionally a fixed duration.

    Attributes:
        name: the phase label (e.g. ``approach``, ``lift``).
        end: the keyframe the phase ends at.
        contacts: (4,) flags held during the phase (left hand, right hand, left foot, right foot).
        duration_s: ``None`` to time the phase with ruckig; else at least this long (s).
        time_scale: the phase runs ``time_scale`` times faster than the motion limits allow: ruckig
            times it under the velocity limits times ``time_scale``, the accelerations times its
            square and the jerks times its cube (a kick's swing through the ball; 1 elsewhere).
    """

    name: str
    end: Keyframe
    contacts: tuple[bool, bool, bool, bool]
    duration_s: float | None = None
    time_scale: float = 1.0


@dataclass(frozen=True)
class PhaseTiming:
    """What ruckig decided for one phase: its duration and the path parameter per tick."""

    duration_s: float
    ticks: int
    alpha: FloatArray


def _limit_table(limits: MotionLimits, objects: int) -> FloatArray:
    """(3, 33 + 4 M) velocity, acceleration and jerk limits of every DoF `_alpha_limits` looks at, in its order.

    The pelvis position (3), the joints (29), the pelvis rotation angle, then the objects' positions (3 each)
    and their rotation angles.
    """
    rows = []
    for linear, joint, angular, carried in (
        (limits.pelvis_velocity, limits.joint_velocity, limits.pelvis_angular_velocity, limits.object_velocity),
        (limits.pelvis_acceleration, limits.joint_acceleration, limits.pelvis_angular_acceleration, limits.pelvis_acceleration),
        (limits.pelvis_jerk, limits.joint_jerk, limits.pelvis_angular_jerk, limits.pelvis_jerk),
    ):
        rows.append(
            np.concatenate([np.full(3, linear), joint, [angular], np.full(3 * objects, carried), np.full(objects, angular)])
        )
    return np.array(rows, dtype=np.float64)


def _alpha_limits(start: Keyframe, end: Keyframe, table: FloatArray) -> tuple[float, float, float]:
    """The tightest bounds on alpha', alpha'', alpha''' over every moving DoF (``table`` from `_limit_table`)."""
    dist = [
        np.abs(end.pelvis_position - start.pelvis_position),
        np.abs(end.joint_positions - start.joint_positions),
        rotation_angle(start.pelvis_quaternion, end.pelvis_quaternion).reshape(1),
    ]
    if len(start.object_poses):
        dist.append(np.abs(end.object_poses[:, :3] - start.object_poses[:, :3]).ravel())
        # Object rotations count like the pelvis rotation (a phase that only turns an object is timed too).
        dist.append(rotation_angle(start.object_poses[:, 3:], end.object_poses[:, 3:]))
    d = np.concatenate(dist)
    moving = d > 1e-12
    if not moving.any():
        return math.inf, math.inf, math.inf
    V, A, J = np.min(table[:, moving] / d[moving], axis=1).tolist()
    return V, A, J


_OTG: Ruckig | None = Ruckig(1)


@atexit.register
def _release_otg() -> None:
    """Free the ruckig solver before the interpreter's teardown, where nanobind would report it as leaked."""
    global _OTG
    _OTG = None


def profile_positions(trajectory: Trajectory, times: FloatArray) -> FloatArray:
    """Positions (N,) of a one-DoF ruckig ``trajectory`` at ``times`` (N,) s, all at once.

    The same arithmetic as ``trajectory.at_time(t)[0][0]`` for each time (the same bits): a
    rest-to-rest profile is 7 pieces of constant jerk; a time falls in the first piece whose
    cumulative end lies after it, and the position is integrated from that piece's start as
    ``p + t (v + t (a / 2 + t j / 6))``; from the end on, the final state is held (no jerk). A
    trajectory with a braking pre-profile or several sections is evaluated by ``at_time``.
    """
    times = np.asarray(times, dtype=np.float64)
    sections = trajectory.profiles
    if len(sections) != 1 or len(sections[0]) != 1 or sections[0][0].brake.duration > 0.0:
        return np.array([trajectory.at_time(float(t))[0][0] for t in times])
    profile = sections[0][0]
    t_sum = np.cumsum(np.asarray(profile.t, dtype=np.float64))
    p, v, a, j = (np.asarray(x, dtype=np.float64) for x in (profile.p, profile.v, profile.a, profile.j))
    piece = np.searchsorted(t_sum, times, side="right")
    inside = piece < len(t_sum)
    k = np.minimum(piece, len(t_sum) - 1)
    since = times - np.where(k > 0, t_sum[np.maximum(k - 1, 0)], 0.0)
    since = np.where(inside, since, times - t_sum[-1])
    last = len(p) - 1
    p0 = np.where(inside, p[k], p[last])
    v0 = np.where(inside, v[k], v[last])
    a0 = np.where(inside, a[k], a[last])
    j0 = np.where(inside, j[k], 0.0)
    return p0 + since * (v0 + since * (a0 / 2 + since * j0 / 6))


def time_phase(
    start: Keyframe,
    end: Keyframe,
    limits: MotionLimits,
    *,
    min_duration_s: float | None = None,
    scaling: TimeScaling = TimeScaling.RUCKIG,
    dt: float = CONTROL_PERIOD_S,
) -> PhaseTiming:
    """Time the straight-line move from ``start`` to ``end`` under ``limits`` with ruckig.

    Returns the duration rounded up to whole ticks (at least one) and ``alpha`` at ticks
    1..N (the start frame, tick 0, belongs to the previous phase); ``alpha[-1] == 1``.
    """
    return _time_phase(start, end, _limit_table(limits, len(start.object_poses)), min_duration_s, scaling, dt)


def _time_phase(
    start: Keyframe, end: Keyframe, table: FloatArray, min_duration_s: float | None, scaling: TimeScaling, dt: float
) -> PhaseTiming:
    """`time_phase` with the limits as a `_limit_table`."""
    V, A, J = _alpha_limits(start, end, table)
    if math.isinf(V):
        duration, trajectory = 0.0, None
    else:
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [1.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V], [A], [J]
        trajectory = Trajectory(1)
        assert _OTG is not None, "ruckig's solver is released only at interpreter exit"
        result = _OTG.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise InvalidReferenceError(f"ruckig could not time the phase: {result}")
        duration = trajectory.duration
    if min_duration_s is not None:
        duration = max(duration, min_duration_s)
    ticks = max(1, math.ceil(duration / dt - 1e-9))
    t = np.arange(1, ticks + 1) * dt
    if trajectory is None:
        alpha = t / (ticks * dt)
    elif scaling is TimeScaling.LINEAR:
        alpha = t / (ticks * dt)
    else:
        # Stretch ruckig's profile over the whole ticks (never faster than ruckig's optimum).
        stretch = trajectory.duration / (ticks * dt)
        alpha = profile_positions(trajectory, np.minimum(t * stretch, trajectory.duration))
        alpha[-1] = 1.0
    return PhaseTiming(ticks * dt, ticks, np.clip(alpha, 0.0, 1.0))


@dataclass(frozen=True)
class Reference:
    """A dense 50 Hz reference segment. T frames; frame ``k`` is at ``time[k] = k * dt`` from the segment start.

    Attributes:
        pelvis_position: (T, 3) m, world.
        pelvis_quaternion: (T, 4) (w, x, y, z).
        joint_positions: (T, 29) rad, canonical order.
        contacts: (T, 4) bool: left hand, right hand, left foot, right foot.
        object_poses: (T, M, 7) predicted object poses (position m, quaternion).
        object_names: the M objects, in that order.
        phase: (T,) int index into ``phase_names``.
        phase_names: the labels of the phases.
        stage: (T,) int stage label.
        body_positions: (T, 5, 3) world positions of `g1.TRACKED_BODIES` (cached FK), m.
        body_rotations: (T, 5, 3, 3) their world rotations.
        dt: s per frame.
    """

    pelvis_position: FloatArray
    pelvis_quaternion: FloatArray
    joint_positions: FloatArray
    contacts: NDArray[np.bool_]
    object_poses: FloatArray
    object_names: tuple[str, ...]
    phase: NDArray[np.int64]
    phase_names: tuple[str, ...]
    stage: NDArray[np.int64]
    body_positions: FloatArray
    body_rotations: FloatArray
    dt: float = CONTROL_PERIOD_S

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.pelvis_position.shape[0])

    @property
    def time(self) -> FloatArray:
        """(T,) s from the segment start."""
        return np.arange(self.num_frames, dtype=np.float64) * self.dt

    @property
    def duration_s(self) -> float:
        """Time of the last frame, s."""
        return (self.num_frames - 1) * self.dt

    def keyframe(self, tick: int) -> Keyframe:
        """The frame at ``tick`` as a keyframe (clamped to the last frame)."""
        k = min(max(int(tick), 0), self.num_frames - 1)
        return Keyframe(
            self.pelvis_position[k].copy(),
            self.pelvis_quaternion[k].copy(),
            self.joint_positions[k].copy(),
            self.object_poses[k].copy(),
        )

    def phase_name(self, tick: int) -> str:
        """The phase label at ``tick`` (clamped)."""
        return self.phase_names[int(self.phase[min(max(int(tick), 0), self.num_frames - 1)])]

    def cut(self, tick: int) -> Reference:
        """The frames 0..``tick`` (inclusive): what was executed before a replan at ``tick``."""
        if not 0 <= tick < self.num_frames:
            raise InvalidReferenceError(f"tick: cannot cut a {self.num_frames}-frame reference at {tick}")
        return _slice(self, slice(0, tick + 1))

    def tail(self, tick: int) -> Reference:
        """The frames ``tick``..T-1: the rest of the plan from ``tick``."""
        if not 0 <= tick < self.num_frames:
            raise InvalidReferenceError(f"tick: cannot take the tail of a {self.num_frames}-frame reference at {tick}")
        return _slice(self, slice(tick, None))

    def concatenate(self, other: Reference, *, atol: float = 1e-9) -> Reference:
        """``self`` then ``other``; ``other`` must start where ``self`` ends (its first frame is dropped)."""
        if other.object_names != self.object_names:
            raise InvalidReferenceError(f"object_names: {other.object_names} differ from {self.object_names}")
        last, first = self.keyframe(self.num_frames - 1), other.keyframe(0)
        gap = max(
            float(np.abs(last.pelvis_position - first.pelvis_position).max()),
            float(np.abs(last.joint_positions - first.joint_positions).max()),
            float(rotation_angle(last.pelvis_quaternion, first.pelvis_quaternion)),
        )
        if gap > atol:
            raise InvalidReferenceError(f"other: starts {gap:.3g} away from where this reference ends")
        names = list(self.phase_names)
        remap = np.array([_index(names, n) for n in other.phase_names], dtype=np.int64)
        rest = _slice(other, slice(1, None))
        return Reference(
            pelvis_position=np.concatenate([self.pelvis_position, rest.pelvis_position]),
            pelvis_quaternion=np.concatenate([self.pelvis_quaternion, rest.pelvis_quaternion]),
            joint_positions=np.concatenate([self.joint_positions, rest.joint_positions]),
            contacts=np.concatenate([self.contacts, rest.contacts]),
            object_poses=np.concatenate([self.object_poses, rest.object_poses]),
            object_names=self.object_names,
            phase=np.concatenate([self.phase, remap[rest.phase]]),
            phase_names=tuple(names),
            stage=np.concatenate([self.stage, rest.stage]),
            body_positions=np.concatenate([self.body_positions, rest.body_positions]),
            body_rotations=np.concatenate([self.body_rotations, rest.body_rotations]),
            dt=self.dt,
        )

    def with_stage(self, stage: int) -> Reference:
        """A copy whose every frame carries stage label ``stage``."""
        return replace(self, stage=np.full(self.num_frames, stage, dtype=np.int64))


def _index(names: list[str], name: str) -> int:
    if name not in names:
        names.append(name)
    return names.index(name)


def _slice(ref: Reference, s: slice) -> Reference:
    return Reference(
        pelvis_position=ref.pelvis_position[s],
        pelvis_quaternion=ref.pelvis_quaternion[s],
        joint_positions=ref.joint_positions[s],
        contacts=ref.contacts[s],
        object_poses=ref.object_poses[s],
        object_names=ref.object_names,
        phase=ref.phase[s],
        phase_names=ref.phase_names,
        stage=ref.stage[s],
        body_positions=ref.body_positions[s],
        body_rotations=ref.body_rotations[s],
        dt=ref.dt,
    )


_TRACKED_FK: ForwardKinematics | None = None


def tracked_fk() -> ForwardKinematics:
    """The (cached) FK of `g1.TRACKED_BODIES`."""
    global _TRACKED_FK
    if _TRACKED_FK is None:
        _TRACKED_FK = ForwardKinematics(g1.TRACKED_BODIES)
    return _TRACKED_FK


def reference_from_arrays(
    *,
    pelvis_position: FloatArray,
    pelvis_quaternion: FloatArray,
    joint_positions: FloatArray,
    contacts: NDArray[np.bool_],
    object_poses: FloatArray | None = None,
    object_names: Sequence[str] = (),
    phase: NDArray[np.int64] | None = None,
    phase_names: Sequence[str] = ("hold",),
    stage: NDArray[np.int64] | None = None,
) -> Reference:
    """A `Reference` from dense arrays (its tracked-body poses computed here, once)."""
    T = len(pelvis_position)
    quat = np.asarray(pelvis_quaternion, dtype=np.float64)
    p_bodies, R_bodies = tracked_fk()(pelvis_position, quat, joint_positions)
    return Reference(
        pelvis_position=np.asarray(pelvis_position, dtype=np.float64),
        pelvis_quaternion=quat,
        joint_positions=np.asarray(joint_positions, dtype=np.float64),
        contacts=np.asarray(contacts, dtype=bool),
        object_poses=np.zeros((T, len(object_names), 7)) if object_poses is None else np.asarray(object_poses, dtype=np.float64),
        object_names=tuple(object_names),
        phase=np.zeros(T, dtype=np.int64) if phase is None else np.asarray(phase, dtype=np.int64),
        phase_names=tuple(phase_names),
        stage=np.zeros(T, dtype=np.int64) if stage is None else np.asarray(stage, dtype=np.int64),
        body_positions=p_bodies,
        body_rotations=R_bodies,
    )


def build_reference(
    start: Keyframe,
    phases: Sequence[Phase],
    *,
    limits: MotionLimits | None = None,
    start_contacts: tuple[bool, bool, bool, bool] = (False, False, True, True),
    object_names: Sequence[str] = (),
    scaling: TimeScaling = TimeScaling.RUCKIG,
    stage: int = 0,
) -> Reference:
    """Interpolate ``phases`` from ``start`` into a dense reference.

    Frame 0 is ``start`` (with ``start_contacts`` and the first phase's label); each phase
    appends its ticks, its last frame being exactly its end keyframe.
    """
    limits = limits or MotionLimits()
    if not phases:
        raise InvalidReferenceError("phases: a reference needs at least one phase")
    m = len(object_names)
    for i, ph in enumerate(phases):
        if ph.end.object_poses.shape != (m, 7):
            raise InvalidReferenceError(f"phases[{i}].end.object_poses: expected shape ({m}, 7), got {ph.end.object_poses.shape}")
    if start.object_poses.shape != (m, 7):
        raise InvalidReferenceError(f"start.object_poses: expected shape ({m}, 7), got {start.object_poses.shape}")
    names: list[str] = []
    pp, pq, jq, cc, op, ph_idx = (
        [start.pelvis_position[None]],
        [start.pelvis_quaternion[None]],
        [start.joint_positions[None]],
        [],
        [],
        [],
    )
    cc.append(np.array([start_contacts], dtype=bool))
    op.append(start.object_poses[None])
    ph_idx.append(np.array([_index(names, phases[0].name)]))
    current = start
    table = _limit_table(limits, m)
    for ph in phases:
        if not (math.isfinite(ph.time_scale) and ph.time_scale > 0):
            raise InvalidReferenceError(f"phase {ph.name!r}: time_scale must be a positive number, got {ph.time_scale!r}")
        scaled = table if ph.time_scale == 1.0 else table * (ph.time_scale ** np.arange(1, 4))[:, None]
        timing = _time_phase(current, ph.end, scaled, ph.duration_s, scaling, CONTROL_PERIOD_S)
        a = timing.alpha
        pp.append(current.pelvis_position + a[:, None] * (ph.end.pelvis_position - current.pelvis_position))
        pq.append(slerp(current.pelvis_quaternion, ph.end.pelvis_quaternion, a))
        jq.append(current.joint_positions + a[:, None] * (ph.end.joint_positions - current.joint_positions))
        cc.append(np.tile(np.array(ph.contacts, dtype=bool), (timing.ticks, 1)))
        if m:
            pos = (
                current.object_poses[None, :, :3]
                + a[:, None, None] * (ph.end.object_poses[:, :3] - current.object_poses[:, :3])[None]
            )
            quats = np.stack([slerp(current.object_poses[i, 3:], ph.end.object_poses[i, 3:], a) for i in range(m)], axis=1)
            op.append(np.concatenate([pos, quats], axis=2))
        else:
            op.append(np.zeros((timing.ticks, 0, 7)))
        ph_idx.append(np.full(timing.ticks, _index(names, ph.name)))
        # The phase ends exactly at its keyframe.
        pp[-1][-1], pq[-1][-1], jq[-1][-1] = ph.end.pelvis_position, ph.end.pelvis_quaternion, ph.end.joint_positions
        if m:
            op[-1][-1] = ph.end.object_poses
        current = ph.end
    T = sum(len(x) for x in pp)
    return reference_from_arrays(
        pelvis_position=np.concatenate(pp),
        pelvis_quaternion=np.concatenate(pq),
        joint_positions=np.concatenate(jq),
        contacts=np.concatenate(cc),
        object_poses=np.concatenate(op),
        object_names=object_names,
        phase=np.concatenate(ph_idx),
        phase_names=names,
        stage=np.full(T, stage, dtype=np.int64),
    )


def transform_reference(reference: Reference, yaw: float, translation: FloatArray) -> Reference:
    """``reference`` moved rigidly: rotated by ``yaw`` about world z, then shifted by ``translation`` (3,)."""
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    t = np.asarray(translation, dtype=np.float64)
    objects = reference.object_poses.copy()
    if objects.size:
        objects[..., :3] = objects[..., :3] @ Rz.T + t
        objects[..., 3:] = quat_multiply(qz, objects[..., 3:])
    return replace(
        reference,
        pelvis_position=reference.pelvis_position @ Rz.T + t,
        pelvis_quaternion=quat_multiply(qz, reference.pelvis_quaternion),
        object_poses=objects,
        body_positions=reference.body_positions @ Rz.T + t,
        body_rotations=Rz @ reference.body_rotations,
    )


def hold_reference(
    keyframe: Keyframe, ticks: int, *, contacts=(False, False, True, True), object_names: Sequence[str] = ()
) -> Reference:
    """A reference that holds ``keyframe`` for ``ticks`` frames (phase ``hold``)."""
    T = max(1, int(ticks))
    return reference_from_arrays(
        pelvis_position=np.tile(keyframe.pelvis_position, (T, 1)),
        pelvis_quaternion=np.tile(keyframe.pelvis_quaternion, (T, 1)),
        joint_positions=np.tile(keyframe.joint_positions, (T, 1)),
        contacts=np.tile(np.asarray(contacts, dtype=bool), (T, 1)),
        object_poses=np.tile(keyframe.object_poses, (T, 1, 1)),
        object_names=object_names,
        phase_names=("hold",),
    )


def pelvis_rotations(reference: Reference) -> FloatArray:
    """(T, 3, 3) pelvis rotations of ``reference``."""
    return quat_to_rotation(reference.pelvis_quaternion)
