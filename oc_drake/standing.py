"""Standing under joint PD: a static feedforward and an ankle balance feedback, in numpy.

The G1's published gains (10 Hz natural frequency) are soft: the two ankles together give
about 57 N m/rad of pitch stiffness, while the robot's weight tips it over the ankles with
about ``m g h`` = 35 kg x 9.81 x 0.7 m = 240 N m/rad. Plain PD toward a standing pose
therefore cannot hold the robot up (it falls forward in about 1.5 s in both simulators,
measured). Two terms, both expressed as offsets of the PD position targets so that the
same joint PD inputs of Drake and MuJoCo carry them:

1. A static feedforward: the joint torques that hold the pose in double support, with
   half the weight on each foot and each foot's centre of pressure under the centre of
   mass; the target moves by ``tau / kp``.
2. A balance feedback: the ankles' pitch and roll targets move with the horizontal
   offset and velocity of the pelvis from where it started over the feet (an ankle
   strategy), and the waist holds the torso upright (the waist pitch PD, 28.5 N m/rad, is
   about as stiff as gravity tips the 13 kg upper body, so without it the torso sinks back
   over about 4 s, measured).

Used by the standing demo and tests; the assisted executor and the policy replace it.
`balance_torques` is the same feedback around a moving reference, batched: the prior of the
``balanced`` action mode (`oc_drake.actions`), which the training env and the Drake policy
executor both add to a residual policy's targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation, yaw_of_rotation, yaw_rotation
from oc_drake.state import RobotState
from oc_drake.statics import center_of_mass_of, mass_model, static_torques

FloatArray = NDArray[np.float64]


def center_of_mass(state: RobotState) -> FloatArray:
    """(3,) whole-body centre of mass in the world, m."""
    return center_of_mass_of(mass_model().pose(state.base_position, state.base_quaternion, state.joint_positions))


def double_support_torques(joint_positions: FloatArray) -> FloatArray:
    """(29,) joint torques, N m, that hold ``joint_positions`` still on flat ground, both feet loaded.

    Each foot carries half the weight with its centre of pressure below the centre of mass
    along the heading and at the ankle sideways. Static: no velocities, pelvis level.
    """
    mm = mass_model()
    pose = mm.pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.asarray(joint_positions, dtype=np.float64))
    com = center_of_mass_of(pose)
    feet = pose.tracked_p[3:5]
    sole_z = feet[:, 2].min() + g1.SOLE_Z
    half_weight = np.array([0.0, 0.0, mm.total_mass * 9.81 / 2])
    return static_torques(pose, [(3 + s, np.array([com[0], feet[s, 1], sole_z]), half_weight) for s in (0, 1)])


@dataclass(frozen=True)
class BalanceGains:
    """Balance gains of `StandingController`.

    Ankle torque per m of pelvis offset and per m/s of pelvis velocity (per ankle), and waist
    torque per rad and rad/s of torso tilt.
    """

    kp_pitch: float = 400.0
    kd_pitch: float = 60.0
    kp_roll: float = 400.0
    kd_roll: float = 60.0
    kp_torso: float = 60.0
    """Waist pitch and roll torque per rad of torso tilt, N m/rad."""
    kd_torso: float = 4.0
    """Waist pitch and roll torque per rad/s of torso tilt rate, N m s/rad."""
    kp_hip_roll: float = 0.0
    """`balance_torques` only: hip roll torque per m of sideways pelvis offset in double support, N m/m (each hip)."""
    kd_hip_roll: float = 0.0
    """`balance_torques` only: hip roll torque per m/s of sideways pelvis velocity in double support, N m s/m."""


class StandingController:
    """PD targets that keep the G1 standing at ``joint_positions``.

    Args:
        joint_positions: (29,) the pose to hold, canonical order, rad.
        base_position: (3,) the pelvis position at the start (the balance reference), m.
        yaw: the robot's heading, rad.
        gains: the ankle balance gains.
    """

    def __init__(
        self, joint_positions: FloatArray, base_position: FloatArray, yaw: float, gains: BalanceGains | None = None
    ) -> None:
        self.q0 = np.asarray(joint_positions, dtype=np.float64).copy()
        self.p_ref = np.asarray(base_position, dtype=np.float64).copy()
        self.R_yaw = yaw_rotation(yaw)
        self.gains = gains or BalanceGains()
        self.feedforward = double_support_torques(self.q0)
        self._ankle_pitch = [g1.JOINT_INDEX[f"{s}_ankle_pitch_joint"] for s in ("left", "right")]
        self._ankle_roll = [g1.JOINT_INDEX[f"{s}_ankle_roll_joint"] for s in ("left", "right")]
        self._waist_pitch = g1.JOINT_INDEX["waist_pitch_joint"]
        self._waist_roll = g1.JOINT_INDEX["waist_roll_joint"]

    def targets(self, state: RobotState) -> FloatArray:
        """(29,) PD position targets for the robot in ``state``, rad."""
        tau = self.feedforward.copy()
        e = self.R_yaw.T @ (state.base_position - self.p_ref)  # offset in the heading frame
        v = self.R_yaw.T @ state.base_linear_velocity
        g = self.gains
        tau[self._ankle_pitch] += g.kp_pitch * e[0] + g.kd_pitch * v[0]
        tau[self._ankle_roll] -= g.kp_roll * e[1] + g.kd_roll * v[1]
        # Keep the torso upright with the waist (its own PD is about as stiff as gravity's tipping).
        R = self.R_yaw.T @ quat_to_rotation(state.base_quaternion)
        tilt = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0]])  # pelvis roll, pitch (small angles)
        w = self.R_yaw.T @ state.base_angular_velocity
        dq, dv = state.joint_positions - self.q0, state.joint_velocities
        tau[self._waist_pitch] -= g.kp_torso * (tilt[1] + dq[self._waist_pitch]) + g.kd_torso * (w[1] + dv[self._waist_pitch])
        tau[self._waist_roll] -= g.kp_torso * (tilt[0] + dq[self._waist_roll]) + g.kd_torso * (w[0] + dv[self._waist_roll])
        return self.q0 + tau / g1.KP


PRIOR_GAINS = BalanceGains(kp_roll=150.0, kd_roll=30.0, kp_hip_roll=400.0, kd_hip_roll=80.0)
"""`balance_torques`' gains: `BalanceGains` with the sideways balance moved from the ankle rolls to the hip rolls in
double support (zero-action falls under the paper's pushes, measured in docs/training.md)."""


def heading(state: RobotState) -> float:
    """The pelvis yaw, rad."""
    return float(yaw_of_rotation(quat_to_rotation(state.base_quaternion)))


def state_balance_torques(
    state: RobotState,
    reference_pelvis: ArrayLike,
    reference_joints: ArrayLike,
    foot_contacts: ArrayLike,
    foot_positions: ArrayLike,
    reference_foot_positions: ArrayLike,
    gains: BalanceGains | None = None,
) -> FloatArray:
    """`balance_torques` of the robot in ``state`` (one robot or a batch), the other arguments as there."""
    return balance_torques(
        state.base_position,
        state.base_quaternion,
        state.base_linear_velocity,
        state.base_angular_velocity,
        state.joint_positions,
        state.joint_velocities,
        reference_pelvis,
        reference_joints,
        foot_contacts,
        foot_positions,
        reference_foot_positions,
        gains,
    )


_ANKLE_PITCH = np.array([g1.JOINT_INDEX[f"{s}_ankle_pitch_joint"] for s in ("left", "right")])
_ANKLE_ROLL = np.array([g1.JOINT_INDEX[f"{s}_ankle_roll_joint"] for s in ("left", "right")])
_HIP_ROLL = np.array([g1.JOINT_INDEX[f"{s}_hip_roll_joint"] for s in ("left", "right")])
_WAIST_PITCH = g1.JOINT_INDEX["waist_pitch_joint"]
_WAIST_ROLL = g1.JOINT_INDEX["waist_roll_joint"]


def balance_torques(
    base_position: ArrayLike,
    base_quaternion: ArrayLike,
    base_linear_velocity: ArrayLike,
    base_angular_velocity: ArrayLike,
    joint_positions: ArrayLike,
    joint_velocities: ArrayLike,
    reference_pelvis: ArrayLike,
    reference_joints: ArrayLike,
    foot_contacts: ArrayLike,
    foot_positions: ArrayLike,
    reference_foot_positions: ArrayLike,
    gains: BalanceGains | None = None,
) -> FloatArray:
    """(N, 29) joint torques, N m, of `StandingController`'s balance feedback around a moving reference (batched).

    The ``balanced`` action mode's prior (`oc_drake.actions`): the stance ankles' pitch and roll push the
    pelvis toward where the reference has it relative to the stance feet, with the reference's velocity (an
    ankle strategy, in the reference's heading frame); in double support the hip rolls push it sideways
    (the legs and the floor form a parallelogram: the load moves between the feet instead of tipping a
    sole); and the waist keeps the torso at the reference's tilt. Relative to the feet, not the world: a robot whose steps land a few centimetres off the plan
    keeps its weight over its own feet instead of leaning toward the planned pelvis. The gains are per ankle of a
    double support with the load shared equally; in double support each ankle's share follows its static load
    (where the pelvis lies along the line between the feet, so the two shares sum to twice the gain: a foot that
    carries little gets little, as an ankle torque on it would only tip it); a foot alone in contact carries both
    shares (twice the gain); a foot out of contact none.
    All inputs take a leading batch axis N (or none: one robot).

    Args:
        base_position: (N, 3) pelvis position, world, m.
        base_quaternion: (N, 4) pelvis orientation (w, x, y, z).
        base_linear_velocity: (N, 3) pelvis velocity, world, m/s.
        base_angular_velocity: (N, 3) pelvis angular velocity, world, rad/s.
        joint_positions: (N, 29) rad.
        joint_velocities: (N, 29) rad/s.
        reference_pelvis: (N, 13) the reference pelvis at the tick: position 3, quaternion 4, linear and
            angular velocity 3 + 3, world (`oc_drake.assist.AssistCommand.pelvis`).
        reference_joints: (N, 29) the reference frame's joints, rad.
        foot_contacts: (N, 2) the reference's left and right foot contact flags (0 or 1).
        foot_positions: (N, 2, 3) the left and right ankle-roll origins, world, m.
        reference_foot_positions: (N, 2, 3) the reference's, m.
        gains: `PRIOR_GAINS` by default.
    """
    g = gains or PRIOR_GAINS
    p = np.atleast_2d(np.asarray(base_position, dtype=np.float64))
    quat = np.atleast_2d(np.asarray(base_quaternion, dtype=np.float64))
    v = np.atleast_2d(np.asarray(base_linear_velocity, dtype=np.float64))
    w = np.atleast_2d(np.asarray(base_angular_velocity, dtype=np.float64))
    q = np.atleast_2d(np.asarray(joint_positions, dtype=np.float64))
    dq = np.atleast_2d(np.asarray(joint_velocities, dtype=np.float64))
    ref = np.atleast_2d(np.asarray(reference_pelvis, dtype=np.float64))
    q_ref = np.atleast_2d(np.asarray(reference_joints, dtype=np.float64))
    feet = np.clip(np.atleast_2d(np.asarray(foot_contacts, dtype=np.float64)), 0.0, 1.0)
    R_ref = quat_to_rotation(ref[:, 3:7])  # (N, 3, 3)
    yaw = np.arctan2(R_ref[:, 1, 0], R_ref[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)

    def heading(x: FloatArray) -> FloatArray:  # world (N, 3) -> the reference heading frame's x, y (N, 2)
        return np.stack([c * x[:, 0] + s * x[:, 1], -s * x[:, 0] + c * x[:, 1]], axis=1)

    count = feet.sum(axis=1, keepdims=True)
    weights = np.where(count > 0, feet / np.maximum(count, 1.0), 0.5)  # (N, 2): the support's share of each foot
    support = np.einsum("nf,nfi->ni", weights, np.asarray(foot_positions, dtype=np.float64).reshape(-1, 2, 3))
    support_ref = np.einsum("nf,nfi->ni", weights, np.asarray(reference_foot_positions, dtype=np.float64).reshape(-1, 2, 3))
    e = heading((p - support) - (ref[:, :3] - support_ref))
    de = heading(v - ref[:, 7:10])
    # The ankles' shares: a foot alone carries both; in double support each foot its static load, from where the
    # pelvis lies between the feet (an ankle torque on a foot that carries little only tips that foot).
    fp = np.asarray(foot_positions, dtype=np.float64).reshape(-1, 2, 3)
    span = fp[:, 0, :2] - fp[:, 1, :2]
    left = np.einsum("ni,ni->n", p[:, :2] - fp[:, 1, :2], span) / np.maximum(np.einsum("ni,ni->n", span, span), 1e-6)
    load = 2.0 * np.stack([np.clip(left, 0.0, 1.0), 1.0 - np.clip(left, 0.0, 1.0)], axis=1)
    share = np.where(count >= 2, load, feet * (2.0 / np.maximum(count, 1.0)))  # (N, 2), summing to 2 in contact
    tau = np.zeros((len(p), g1.NUM_JOINTS))
    tau[:, _ANKLE_PITCH] += share * (g.kp_pitch * e[:, :1] + g.kd_pitch * de[:, :1])
    tau[:, _ANKLE_ROLL] -= share * (g.kp_roll * e[:, 1:2] + g.kd_roll * de[:, 1:2])
    # Sideways in double support the legs and the floor form a parallelogram: the hip rolls move the load between
    # the feet (the centre of pressure spans both), where an ankle roll beyond about 6 N m tips its 7.6 cm wide sole.
    both = (count >= 2).astype(np.float64)  # (N, 1)
    tau[:, _HIP_ROLL] += both * (g.kp_hip_roll * e[:, 1:2] + g.kd_hip_roll * de[:, 1:2])
    # The torso: the pelvis tilt relative to the reference's (small angles), with the waist's own offset.
    R_rel = np.einsum("nji,njk->nik", R_ref, quat_to_rotation(quat))
    tilt_roll = 0.5 * (R_rel[:, 2, 1] - R_rel[:, 1, 2])
    tilt_pitch = 0.5 * (R_rel[:, 0, 2] - R_rel[:, 2, 0])
    w_ref = np.einsum("nji,nj->ni", R_ref, w - ref[:, 10:13])
    e_q = q - q_ref
    tau[:, _WAIST_PITCH] -= g.kp_torso * (tilt_pitch + e_q[:, _WAIST_PITCH]) + g.kd_torso * (w_ref[:, 1] + dq[:, _WAIST_PITCH])
    tau[:, _WAIST_ROLL] -= g.kp_torso * (tilt_roll + e_q[:, _WAIST_ROLL]) + g.kd_torso * (w_ref[:, 0] + dq[:, _WAIST_ROLL])
    return tau
