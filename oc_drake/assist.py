"""The assisted executor's controller, in numpy: joint PD targets with static feedforward, and a pelvis wrench.

Until CF-Track is trained, the ``assisted`` executor makes the physical closed loop real:

1. **Joints.** PD toward the planned joint positions and velocities, with a static
   feedforward carried as an offset of the PD targets (``q* = q_plan + tau / kp``, as the
   standing controller does, so Drake's and MuJoCo's PD inputs carry it). ``tau`` holds the
   planned pose against gravity with the feet loaded as the plan's contacts say, and makes
   the hands squeeze the object they hold: each palm presses with the normal force that
   friction needs to carry the object's weight (times a safety factor) and lifts half of
   it. These are torques the robot's own motors give; the G1's published gains are too soft
   to hold a pose or a box without them (see `oc_drake.standing`, ``g1_facts.md``).
2. **Pelvis wrench ("marionette").** A spring-damper force and torque on the pelvis toward
   the planned pelvis pose, each clipped to a bound. This is the assist: no robot has it.
   The executor integrates the force norm (N s) and the torque norm (N m s) and every run
   reports them, so nobody mistakes the assisted loop for a controller that could run on
   hardware.

Objects move only through contact: nothing here touches them.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import acos, nan, sqrt

import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1
from oc_drake.reference import Reference
from oc_drake.spatial import quat_to_rotation, yaw_of_rotation, yaw_rotation
from oc_drake.state import ObjectStates
from oc_drake.statics import center_of_mass_of, mass_model, static_torques

FloatArray = NDArray[np.float64]
G = 9.81
ARM_JOINTS = np.array([any(k in n for k in ("shoulder", "elbow", "wrist")) for n in g1.JOINT_NAMES])
"""(29,) which canonical joints belong to the arms."""
HAND_FRICTION = 0.8
"""Friction coefficient of the rubber hands (`oc_drake.models.drake_builder`)."""


@dataclass(frozen=True)
class AssistGains:
    """Gains and bounds of the assisted executor.

    The servo is explicit, at the physics rate (5 ms): its damping must keep ``kd h / m``
    (and ``kd h / I``) well below 2 for the body it pushes, or that body chatters (at the
    50 Hz control rate a 40 N m s/rad damping on the pelvis spun it at 4 rad/s, measured).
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
        grip_safety: squeeze force over the least force friction needs to hold the object. At 3 the
            squeeze of a 2 kg box (37 N a hand) alone asked 3.9 of the wrist yaw's 5 N m (and 2.6 of
            the wrist pitch's 5): the wrists saturated, the box turned 39 degrees in the hands a second
            after the lift, and 7 of 9 floor seeds of carry-box succeeded. At 2 (25 N, 2.6 N m at the
            wrist yaw) it turned 24 degrees and all 9 succeeded (measured; 4 tilted it 51 degrees).
        min_squeeze: the least squeeze per hand, N (a light object still needs a firm grip).
        kp_hold: torque the hands put on a held object per rad of its tilt about the palms' axis
            from its planned orientation, N m/rad (the robot's own joints, through the grip).
            Two palms are a hinge: held above its centre of mass a box is a pendulum of about
            1 Hz, near the stepping rate, and swung by up to 50 degrees without this.
        kd_hold: per rad/s of the object's rate about that axis, N m s/rad.
        max_hold_torque: bound on that torque, N m (about what the grip's friction can pass).
        stiffness_scale: extra joint stiffness, as a multiple of each actuator's ``kp``,
            added by the executor at the physics rate (`joint_servo_targets`). The published
            gains give the arms a bandwidth of about 1 Hz under their own inertia: with them
            alone the palms lagged the plan by 10 to 20 cm in a crouch (measured). No extra
            damping: the actuators' own (implicit) damping stays, and explicit damping on a
            wrist's 5 g m^2 would chatter at 5 ms.
        arm_stiffness_scale: the same for the arm joints (shoulders, elbows, wrists).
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
    stiffness_scale: float = 3.0
    arm_stiffness_scale: float = 3.0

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
    """

    joint_targets: FloatArray
    joint_velocities: FloatArray
    feedforward: FloatArray
    pelvis: FloatArray
    squeeze: FloatArray
    grasped: str | None


def _clip_norm(v: FloatArray, bound: float) -> FloatArray:
    n = sqrt(float(np.dot(v, v)))  # what np.linalg.norm computes for a vector
    return v * (bound / n) if n > bound else v


def rotation_error(R_desired: FloatArray, R: FloatArray) -> FloatArray:
    """(3,) the rotation vector, world frame, that turns ``R`` into ``R_desired``, rad."""
    # In Python floats: numpy's per-call cost dominates on 3 x 3 matrices (the physics-rate servo calls this).
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = np.asarray(R_desired, dtype=np.float64).tolist()
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = np.asarray(R, dtype=np.float64).tolist()
    # E = R_desired R^T, E_ij = sum_k a_ik b_jk
    e00 = a00 * b00 + a01 * b01 + a02 * b02
    e01 = a00 * b10 + a01 * b11 + a02 * b12
    e02 = a00 * b20 + a01 * b21 + a02 * b22
    e10 = a10 * b00 + a11 * b01 + a12 * b02
    e11 = a10 * b10 + a11 * b11 + a12 * b12
    e12 = a10 * b20 + a11 * b21 + a12 * b22
    e20 = a20 * b00 + a21 * b01 + a22 * b02
    e21 = a20 * b10 + a21 * b11 + a22 * b12
    e22 = a20 * b20 + a21 * b21 + a22 * b22
    cos = (e00 + e11 + e22 - 1.0) / 2.0
    angle = acos(1.0 if cos > 1.0 else -1.0 if cos < -1.0 else cos) if cos == cos else nan
    x, y, z = e21 - e12, e02 - e20, e10 - e01
    s = sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        if angle < 1.0:
            return np.zeros(3)
        M = (np.array([[e00, e01, e02], [e10, e11, e12], [e20, e21, e22]]) + np.eye(3)) / 2.0  # a half turn: E = 2 a a^T - I
        i = int(np.argmax(np.diag(M)))
        return M[:, i] / np.sqrt(M[i, i]) * angle
    return np.array([x / s * angle, y / s * angle, z / s * angle])


def combined_friction(a: float, b: float) -> float:
    """Drake's combination of two Coulomb coefficients, ``2ab / (a + b)``."""
    return 2.0 * a * b / (a + b) if a + b > 0 else 0.0


class AssistedController:
    """The assisted executor's core: a reference frame and the measured state in, an `AssistCommand` out.

    Args:
        masses: object name -> mass, kg (the objects the hands may hold).
        frictions: object name -> Coulomb friction coefficient.
        gains: gains and bounds.
    """

    def __init__(self, masses: dict[str, float], frictions: dict[str, float], gains: AssistGains | None = None) -> None:
        self.masses = dict(masses)
        self.frictions = dict(frictions)
        self.gains = gains or AssistGains()
        self._mm = mass_model()

    def grasped_object(self, ref: Reference, k: int, palms: FloatArray) -> str | None:
        """The object both planned palms hold from opposite sides at frame ``k``, or ``None``."""
        if not (ref.contacts[k, 0] and ref.contacts[k, 1]):
            return None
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
            d = float(np.linalg.norm(palms[0] + t * span - c))
            if 0.1 < t < 0.9 and d < best_d:
                best, best_d = name, d
        return best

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
        palms = np.stack([pose.tracked_p[1 + h] + pose.tracked_R[1 + h] @ g1.HAND_PALM_POINT[b] for h, b in
                          enumerate((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY))])  # fmt: skip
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
            lift = np.array([0.0, 0.0, mass * G / 2.0])
            # The forces of the object on the hands: it pushes each palm outwards and pulls it down.
            forces.append((1, palms[0], -(normal * n + lift)))
            forces.append((2, palms[1], -(-normal * n + lift)))
            if objects is not None and grasped in objects.names:
                hold = self._hold_torque(ref, k, grasped, objects, n)
                torques = [(1, -hold / 2.0), (2, -hold / 2.0)]  # the object's reaction on each hand
            squeeze[:] = normal
            carried = mass
        forces.extend(self._feet_forces(ref, k, pose, carried))
        tau = static_torques(pose, forces, torques)
        targets = q_plan + tau / g1.KP
        R_plan = quat_to_rotation(quat_plan)
        w_plan = rotation_error(quat_to_rotation(ref.pelvis_quaternion[k1]), R_plan) / dt
        pelvis = np.concatenate([p_plan, quat_plan, (ref.pelvis_position[k1] - p_plan) / dt, w_plan])
        return AssistCommand(targets, v_plan, tau, pelvis, squeeze, grasped)

    def _hold_torque(self, ref: Reference, k: int, name: str, objects: ObjectStates, axis: FloatArray) -> FloatArray:
        """(3,) the torque the hands put on held object ``name``: back toward its planned tilt about ``axis``."""
        g = self.gains
        planned = ref.object_poses[k, ref.object_names.index(name)]
        j = objects.names.index(name)
        error = float(rotation_error(quat_to_rotation(planned[3:]), quat_to_rotation(objects.poses[j, 3:])) @ axis)
        rate = float(objects.velocities[j, 3:] @ axis)
        return _clip_norm((g.kp_hold * error - g.kd_hold * rate) * axis, g.max_hold_torque)

    def _feet_forces(self, ref: Reference, k: int, pose, carried: float) -> list[tuple[int, FloatArray, FloatArray]]:  # type: ignore[no-untyped-def]
        """The ground's push on the feet the plan has in contact, under the planned centre of mass."""
        on = ref.contacts[k, 2:4]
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


def joint_servo_targets(
    command: AssistCommand | FloatArray, elapsed_s: float, joint_positions: FloatArray, gains: AssistGains
) -> FloatArray:
    """(29,) PD position targets now: the plan moved on by ``elapsed_s``, the feedforward, the extra stiffness.

    Args:
        command: an `AssistCommand`, or its packed form (`pack_joint_command`).
        elapsed_s: time since the command was made, s.
        joint_positions: (29,) measured, rad.
        gains: gains (``stiffness_scale``).
    """
    packed = pack_joint_command(command) if isinstance(command, AssistCommand) else command
    n = g1.NUM_JOINTS
    q_plan = packed[n : 2 * n] + packed[2 * n : 3 * n] * elapsed_s
    return q_plan + packed[3 * n : 4 * n] / g1.KP + gains.stiffness(q_plan - joint_positions)


def pack_joint_command(command: AssistCommand) -> FloatArray:
    """(116,) what the physics-rate servo needs of a command: targets, plan positions, plan velocities, feedforward."""
    q_plan = command.joint_targets - command.feedforward / g1.KP
    return np.concatenate([command.joint_targets, q_plan, command.joint_velocities, command.feedforward])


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

    Args:
        target: (13,) `AssistCommand.pelvis`, set ``elapsed_s`` ago (the target moves on at
            its planned velocity in between).
        elapsed_s: time since the target was set, s.
        position: (3,) the pelvis now, world, m.
        quaternion: (4,) its orientation (w, x, y, z).
        linear_velocity: (3,) world, m/s.
        angular_velocity: (3,) world, rad/s.
        torso_position: (3,) the torso link's origin now, world, m (where the couple's force acts).
        gains: gains and bounds.
    """
    # In Python floats, element by element as the numpy form computes them: on 3-vectors numpy's
    # per-call cost dominates (this runs at the physics rate).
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

    def rotation(w: float, x: float, y: float, z: float) -> FloatArray:
        """`quat_to_rotation` of one quaternion."""
        ww, xx, yy, zz = w * w, x * x, y * y, z * z
        xy, xz, yz, wx_, wy_, wz_ = x * y, x * z, y * z, w * x, w * y, w * z
        return np.array(
            [
                [ww + xx - yy - zz, 2.0 * (xy - wz_), 2.0 * (xz + wy_)],
                [2.0 * (xy + wz_), ww - xx + yy - zz, 2.0 * (yz - wx_)],
                [2.0 * (xz - wy_), 2.0 * (yz + wx_), ww - xx - yy + zz],
            ]
        )

    q = np.asarray(quaternion, dtype=np.float64).tolist()
    r0, r1, r2 = rotation_error(rotation(qw, qx, qy, qz), rotation(q[0], q[1], q[2], q[3])).tolist()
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
