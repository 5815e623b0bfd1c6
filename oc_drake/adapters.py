"""The two places where simulator state becomes `RobotState` and back.

Drake orders the G1's floating base as quaternion (w, x, y, z) then position, and its
velocity as angular then linear, both expressed in the world. MuJoCo's free joint is
position then quaternion (w, x, y, z), its velocity linear (world frame) then angular
expressed in the body frame. Joints are mapped by name to the canonical order.
Nothing else in the code base converts floating-base conventions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import ObjectState, RobotState

IntArray = NDArray[np.intp]


class DrakeRobotAdapter:
    """Read and write the G1's state in a Drake plant context.

    Args:
        plant: a finalized `MultibodyPlant` holding the G1.
        robot: the G1's `ModelInstanceIndex`.
    """

    def __init__(self, plant: Any, robot: Any) -> None:
        self._plant = plant
        self._robot = robot
        base = plant.GetBodyByName(g1.BASE_BODY, robot)
        if not base.is_floating_base_body():
            raise ValueError("the G1 pelvis is not a floating body in this plant")
        self._q_base = base.floating_positions_start()
        self._v_base = base.floating_velocities_start_in_v()
        self._q_joint = np.array([plant.GetJointByName(n, robot).position_start() for n in g1.JOINT_NAMES])
        self._v_joint = np.array([plant.GetJointByName(n, robot).velocity_start() for n in g1.JOINT_NAMES])
        self._nq, self._nv = plant.num_positions(), plant.num_velocities()

    def from_vectors(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> RobotState:
        """The `RobotState` in the plant's full position and velocity vectors (nq,) and (nv,).

        The base quaternion comes out normalised. A discrete `MultibodyPlant` lets the length of
        a floating body's quaternion drift (Drake issue 14800: it normalises before every use, but
        never in the state), and the numpy kinematics take a unit quaternion (docs/closed_loop.md
        has the drift measured in a long run).
        """
        qb, vb = self._q_base, self._v_base
        quat = q[qb : qb + 4]
        return RobotState(
            base_position=q[qb + 4 : qb + 7].copy(),
            base_quaternion=quat / np.sqrt(quat @ quat),
            base_linear_velocity=v[vb + 3 : vb + 6].copy(),
            base_angular_velocity=v[vb : vb + 3].copy(),
            joint_positions=q[self._q_joint].copy(),
            joint_velocities=v[self._v_joint].copy(),
        )

    def robot_state(self, plant_context: Any) -> RobotState:
        """The G1's state in ``plant_context``."""
        return self.from_vectors(self._plant.GetPositions(plant_context), self._plant.GetVelocities(plant_context))

    def to_vectors(self, state: RobotState, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        """Write ``state`` into the full plant vectors ``q`` (nq,) and ``v`` (nv,) in place."""
        qb, vb = self._q_base, self._v_base
        q[qb : qb + 4] = state.base_quaternion
        q[qb + 4 : qb + 7] = state.base_position
        v[vb : vb + 3] = state.base_angular_velocity
        v[vb + 3 : vb + 6] = state.base_linear_velocity
        q[self._q_joint] = state.joint_positions
        v[self._v_joint] = state.joint_velocities

    def set_state(self, plant_context: Any, state: RobotState) -> None:
        """Write ``state`` into ``plant_context`` (other model instances keep theirs)."""
        q = self._plant.GetPositions(plant_context).copy()
        v = self._plant.GetVelocities(plant_context).copy()
        self.to_vectors(state, q, v)
        self._plant.SetPositions(plant_context, q)
        self._plant.SetVelocities(plant_context, v)


def drake_object_state(plant: Any, plant_context: Any, body: Any) -> ObjectState:
    """A free object's state in a Drake plant context."""
    X = plant.EvalBodyPoseInWorld(plant_context, body)
    V = plant.EvalBodySpatialVelocityInWorld(plant_context, body)
    return ObjectState(
        position=np.array(X.translation()),
        quaternion=np.array(X.rotation().ToQuaternion().wxyz()),
        linear_velocity=np.array(V.translational()),
        angular_velocity=np.array(V.rotational()),
    )


class MujocoRobotAdapter:
    """Read and write the G1's state in MuJoCo ``qpos`` / ``qvel`` arrays.

    Works on one `MjData` or on stacked (N, nq) and (N, nv) arrays of a batch.

    Args:
        model: the `MjModel` holding the G1 (its pelvis free joint and 29 hinges, named as in the URDF).
        base_joint: the name of the pelvis free joint.
    """

    def __init__(self, model: Any, base_joint: str = "floating_base") -> None:
        import mujoco

        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, base_joint)
        if jid < 0 or model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"no free joint named {base_joint!r} in this model")
        self._q_base = int(model.jnt_qposadr[jid])
        self._v_base = int(model.jnt_dofadr[jid])
        ids = []
        for name in g1.JOINT_NAMES:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ValueError(f"no joint named {name!r} in this model")
            ids.append(j)
        self._q_joint = np.array([model.jnt_qposadr[j] for j in ids])
        self._v_joint = np.array([model.jnt_dofadr[j] for j in ids])

    def from_vectors(self, qpos: NDArray[np.float64], qvel: NDArray[np.float64]) -> RobotState:
        """The `RobotState` in ``qpos`` (..., nq) and ``qvel`` (..., nv)."""
        qb, vb = self._q_base, self._v_base
        quat = qpos[..., qb + 3 : qb + 7].copy()
        w_body = qvel[..., vb + 3 : vb + 6]
        return RobotState(
            base_position=qpos[..., qb : qb + 3].copy(),
            base_quaternion=quat,
            base_linear_velocity=qvel[..., vb : vb + 3].copy(),
            base_angular_velocity=np.einsum("...ij,...j->...i", quat_to_rotation(quat), w_body),
            joint_positions=qpos[..., self._q_joint].copy(),
            joint_velocities=qvel[..., self._v_joint].copy(),
        )

    def robot_state(self, data: Any) -> RobotState:
        """The G1's state in one `MjData`."""
        return self.from_vectors(data.qpos, data.qvel)

    def to_vectors(self, state: RobotState, qpos: NDArray[np.float64], qvel: NDArray[np.float64]) -> None:
        """Write ``state`` into ``qpos`` (..., nq) and ``qvel`` (..., nv) in place."""
        qb, vb = self._q_base, self._v_base
        qpos[..., qb : qb + 3] = state.base_position
        qpos[..., qb + 3 : qb + 7] = state.base_quaternion
        qvel[..., vb : vb + 3] = state.base_linear_velocity
        R = quat_to_rotation(state.base_quaternion)
        qvel[..., vb + 3 : vb + 6] = np.einsum("...ji,...j->...i", R, state.base_angular_velocity)
        qpos[..., self._q_joint] = state.joint_positions
        qvel[..., self._v_joint] = state.joint_velocities

    def set_state(self, data: Any, state: RobotState) -> None:
        """Write ``state`` into one `MjData` (call ``mj_forward`` after, as usual)."""
        self.to_vectors(state, data.qpos, data.qvel)


def mujoco_object_state(model: Any, data: Any, joint: str) -> ObjectState:
    """A free object's state from its free joint called ``joint`` in an `MjData`."""
    import mujoco

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    qa, va = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
    quat = data.qpos[qa + 3 : qa + 7].copy()
    return ObjectState(
        position=data.qpos[qa : qa + 3].copy(),
        quaternion=quat,
        linear_velocity=data.qvel[va : va + 3].copy(),
        angular_velocity=quat_to_rotation(quat) @ data.qvel[va + 3 : va + 6],
    )
