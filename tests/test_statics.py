"""`oc_drake.statics` against Drake's and MuJoCo's own multibody computations.

The references: the joint part of Drake's `CalcGravityGeneralizedForces` (the generalized
forces gravity applies: the torque that holds the pose is its negative) and of MuJoCo's
``qfrc_bias`` at zero velocity (the torque that holds it), mapped by joint name; for external
forces and torques, the transposes of Drake's and MuJoCo's Jacobians at the point of application.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from oc_drake.adapters import DrakeRobotAdapter, MujocoRobotAdapter
from oc_drake.models import g1
from oc_drake.state import RobotState
from oc_drake.statics import center_of_mass_of, mass_model, static_torques

RTOL = 1e-6
"""Relative agreement asked of every comparison (the measured worst is near 3e-15)."""


def _random_states(n: int, seed: int) -> list[RobotState]:
    rng = np.random.default_rng(seed)
    lower, upper = g1.joint_limits()
    states = []
    for _ in range(n):
        quat = rng.normal(size=4)
        states.append(
            RobotState(
                base_position=rng.uniform(-2.0, 2.0, 3),
                base_quaternion=quat / np.linalg.norm(quat),
                base_linear_velocity=np.zeros(3),
                base_angular_velocity=np.zeros(3),
                joint_positions=rng.uniform(lower, upper),
                joint_velocities=np.zeros(g1.NUM_JOINTS),
            )
        )
    return states


STATES = _random_states(20, seed=0)


@pytest.fixture(scope="module")
def drake(drake_scene):
    scene, _, context = drake_scene
    root = context.Clone()
    plant_context = scene.plant.GetMyContextFromRoot(root)
    columns = np.array([scene.plant.GetJointByName(n, scene.robot).velocity_start() for n in g1.JOINT_NAMES])
    return scene, root, plant_context, DrakeRobotAdapter(scene.plant, scene.robot), columns


@pytest.fixture(scope="module")
def mujoco_model(mujoco_scene):
    model = mujoco_scene.model
    columns = np.array([model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in g1.JOINT_NAMES])
    return model, mujoco.MjData(model), MujocoRobotAdapter(model), columns


def _close(got: np.ndarray, want: np.ndarray) -> None:
    """Agreement to ``RTOL`` of the largest entry (a torque near zero is compared at the scale of the others)."""
    np.testing.assert_allclose(got, want, rtol=0.0, atol=RTOL * max(float(np.abs(want).max()), 1.0))


def _pose(state: RobotState):
    return mass_model().pose(state.base_position, state.base_quaternion, state.joint_positions)


@pytest.mark.parametrize("k", range(len(STATES)))
def test_gravity_torques_equal_drakes_gravity_generalized_forces(drake, k: int) -> None:
    scene, _, plant_context, adapter, columns = drake
    state = STATES[k]
    adapter.set_state(plant_context, state)
    # Drake: the generalized forces gravity applies; holding the pose takes their opposite.
    want = -scene.plant.CalcGravityGeneralizedForces(plant_context)[columns]
    got = static_torques(_pose(state), [])
    assert np.abs(want).max() > 1.0  # the test compares real loads, not zeros
    _close(got, want)


@pytest.mark.parametrize("k", range(len(STATES)))
def test_gravity_torques_equal_mujocos_bias_at_rest(mujoco_model, k: int) -> None:
    model, data, adapter, columns = mujoco_model
    state = STATES[k]
    adapter.set_state(data, state)
    mujoco.mj_forward(model, data)
    # MuJoCo: qfrc_bias at zero velocity is the torque that holds the pose against gravity.
    _close(static_torques(_pose(state), []), data.qfrc_bias[columns])


def test_the_whole_body_centre_of_mass_equals_drakes(drake) -> None:
    scene, _, plant_context, adapter, _ = drake
    for state in STATES[:5]:
        adapter.set_state(plant_context, state)
        want = scene.plant.CalcCenterOfMassPositionInWorld(plant_context, [scene.robot])
        np.testing.assert_allclose(center_of_mass_of(_pose(state)), want, rtol=0.0, atol=1e-9)


def _external(seed: int):
    """A random tracked body, a point near it (world), a force (N) and a torque (N m)."""
    rng = np.random.default_rng(seed)
    return (
        int(rng.integers(0, len(g1.TRACKED_BODIES))),
        0.2 * rng.normal(size=3),
        100.0 * rng.normal(size=3),
        10.0 * rng.normal(size=3),
    )


@pytest.mark.parametrize("k", range(10))
def test_a_force_and_a_torque_on_a_body_equal_drakes_jacobian_transpose(drake, k: int) -> None:
    scene, _, plant_context, adapter, columns = drake
    state = STATES[k]
    adapter.set_state(plant_context, state)
    row, offset, force, torque = _external(100 + k)
    pose = _pose(state)
    point = pose.tracked_p[row] + offset
    plant = scene.plant
    frame = scene.bodies[g1.TRACKED_BODIES[row]].body_frame()
    X_WB = plant.CalcRelativeTransform(plant_context, plant.world_frame(), frame)
    p_BQ = X_WB.inverse().multiply(point)
    world = plant.world_frame()
    Jv = plant.CalcJacobianTranslationalVelocity(plant_context, JacobianWrtVariable.kV, frame, p_BQ, world, world)
    Jw = plant.CalcJacobianAngularVelocity(plant_context, JacobianWrtVariable.kV, frame, world, world)
    # The world pushes on the robot with (force at point, torque); the joints must give -J^T of it.
    want = -(Jv.T @ force + Jw.T @ torque)[columns]
    got = static_torques(pose, [(row, point, force)], [(row, torque)]) - static_torques(pose, [])
    assert np.abs(want).max() > 1.0
    _close(got, want)


@pytest.mark.parametrize("k", range(10))
def test_a_force_at_a_point_equals_mujocos_jacobian_transpose(mujoco_model, k: int) -> None:
    model, data, adapter, columns = mujoco_model
    state = STATES[10 + k]
    adapter.set_state(data, state)
    mujoco.mj_forward(model, data)
    row, offset, force, torque = _external(200 + k)
    pose = _pose(state)
    point = pose.tracked_p[row] + offset
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.TRACKED_BODIES[row])
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, jacr, point, body)
    want = -(jacp.T @ force + jacr.T @ torque)[columns]
    got = static_torques(pose, [(row, point, force)], [(row, torque)]) - static_torques(pose, [])
    _close(got, want)


def test_two_forces_add(drake) -> None:
    """The loads of two bodies add: a foot's and a hand's together equal the sum of each alone."""
    state = STATES[3]
    pose = _pose(state)
    a = (3, pose.tracked_p[3], np.array([10.0, -5.0, 300.0]))
    b = (1, pose.tracked_p[1] + np.array([0.0, 0.1, 0.0]), np.array([-20.0, 30.0, -10.0]))
    free = static_torques(pose, [])
    both = static_torques(pose, [a, b]) - free
    _close(both, (static_torques(pose, [a]) - free) + (static_torques(pose, [b]) - free))


def test_the_pose_puts_the_tracked_bodies_where_drake_does(drake) -> None:
    scene, _, plant_context, adapter, _ = drake
    for state in STATES[:5]:
        adapter.set_state(plant_context, state)
        pose = _pose(state)
        for row, name in enumerate(g1.TRACKED_BODIES):
            X = scene.plant.EvalBodyPoseInWorld(plant_context, scene.bodies[name])
            np.testing.assert_allclose(pose.tracked_p[row], X.translation(), rtol=0.0, atol=1e-9)
            np.testing.assert_allclose(pose.tracked_R[row], X.rotation().matrix(), rtol=0.0, atol=1e-9)
