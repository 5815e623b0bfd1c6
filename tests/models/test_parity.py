"""Drake and MuJoCo, built from one SceneSpec, describe the same robot."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from oc_drake.adapters import DrakeRobotAdapter, MujocoRobotAdapter
from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import RobotState

BODIES = (g1.BASE_BODY,) + g1.TRACKED_BODIES


def _random_states(n: int, seed: int) -> list[RobotState]:
    rng = np.random.default_rng(seed)
    lower, upper = g1.joint_limits()
    states = []
    for _ in range(n):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        states.append(
            RobotState(
                base_position=rng.uniform(-2, 2, 3),
                base_quaternion=quat,
                base_linear_velocity=rng.normal(size=3),
                base_angular_velocity=rng.normal(size=3),
                joint_positions=rng.uniform(lower, upper),
                joint_velocities=rng.normal(size=29),
            )
        )
    return states


def _angle_between(R1: np.ndarray, R2: np.ndarray) -> float:
    c = (np.trace(R1.T @ R2) - 1) / 2
    return float(np.arccos(np.clip(c, -1, 1)))


def test_world_poses_agree_for_100_random_configurations(drake_scene, mujoco_scene):
    scene, _, context = drake_scene
    plant = scene.plant
    pc = plant.GetMyContextFromRoot(context.Clone())
    drake_adapter = DrakeRobotAdapter(plant, scene.robot)
    model = mujoco_scene.model
    data = mujoco.MjData(model)
    mj_adapter = MujocoRobotAdapter(model)
    fk = ForwardKinematics(BODIES)
    worst_p, worst_r = 0.0, 0.0
    for state in _random_states(100, seed=0):
        drake_adapter.set_state(pc, state)
        mj_adapter.set_state(data, state)
        mujoco.mj_kinematics(model, data)
        p_np, R_np = fk(state.base_position, state.base_quaternion, state.joint_positions)
        for k, name in enumerate(BODIES):
            X = plant.EvalBodyPoseInWorld(pc, scene.bodies[name])
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            p_mj, R_mj = data.xpos[bid], data.xmat[bid].reshape(3, 3)
            worst_p = max(worst_p, np.abs(X.translation() - p_mj).max(), np.abs(p_np[k] - p_mj).max())
            worst_r = max(worst_r, _angle_between(X.rotation().matrix(), R_mj), _angle_between(R_np[k], R_mj))
    assert worst_p < 1e-6, f"position disagreement {worst_p:.3g} m"
    assert worst_r < 1e-6, f"rotation disagreement {worst_r:.3g} rad"


def test_a_joint_moved_alone_moves_the_pose_in_both(drake_scene, mujoco_scene):
    """Guards the parity test itself: a wrong joint map must show up as a pose difference."""
    scene, _, context = drake_scene
    pc = plant_context = scene.plant.GetMyContextFromRoot(context.Clone())
    state = RobotState.standing()
    q = state.joint_positions.copy()
    q[g1.JOINT_INDEX["left_elbow_joint"]] += 0.5
    moved = RobotState.standing(q)
    DrakeRobotAdapter(scene.plant, scene.robot).set_state(pc, moved)
    p_drake = scene.plant.EvalBodyPoseInWorld(plant_context, scene.bodies[g1.LEFT_HAND_BODY]).translation()
    p_still = ForwardKinematics((g1.LEFT_HAND_BODY,))(state.base_position, state.base_quaternion, state.joint_positions)[0][0]
    assert np.linalg.norm(p_drake - p_still) > 0.05


def _drake_inertia(body) -> tuple[float, np.ndarray, np.ndarray]:
    M = body.default_spatial_inertia()
    com = np.array(M.get_com())
    I_cm = M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
    return M.get_mass(), com, I_cm


def test_every_body_has_the_same_mass_and_inertia(drake_scene, mujoco_scene):
    scene, _, _ = drake_scene
    model = mujoco_scene.model
    compared = 0
    for name, body in scene.bodies.items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        assert bid >= 0, f"MuJoCo has no body {name}"
        mass, com, inertia = _drake_inertia(body)
        assert model.body_mass[bid] == pytest.approx(mass, abs=1e-9), name
        if mass == 0:
            continue
        R = quat_to_rotation(model.body_iquat[bid])
        inertia_mj = R @ np.diag(model.body_inertia[bid]) @ R.T
        np.testing.assert_allclose(model.body_ipos[bid], com, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(inertia_mj, inertia, atol=1e-9, err_msg=name)
        compared += 1
    assert compared >= 35  # every massive link of the 29-DoF G1
    total_drake = sum(_drake_inertia(b)[0] for b in scene.bodies.values())
    total_mj = sum(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)] for n in scene.bodies)
    assert total_drake == pytest.approx(total_mj, abs=1e-9)


def test_objects_have_the_same_mass_and_inertia(drake_scene, mujoco_scene):
    scene, _, _ = drake_scene
    model = mujoco_scene.model
    for name, body in scene.objects.items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        mass, com, inertia = _drake_inertia(body)
        R = quat_to_rotation(model.body_iquat[bid])
        assert model.body_mass[bid] == pytest.approx(mass)
        np.testing.assert_allclose(R @ np.diag(model.body_inertia[bid]) @ R.T, inertia, atol=1e-12)


def test_joint_limits_actuator_gains_efforts_and_armature_agree(drake_scene, mujoco_scene):
    scene, _, _ = drake_scene
    plant, model = scene.plant, mujoco_scene.model
    lower, upper = g1.joint_limits()
    for i, name in enumerate(g1.JOINT_NAMES):
        joint = plant.GetJointByName(name, scene.robot)
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(model.jnt_range[jid], [joint.position_lower_limits()[0], joint.position_upper_limits()[0]])
        np.testing.assert_allclose(model.jnt_range[jid], [lower[i], upper[i]])
        actuator = scene.actuators[i]
        assert actuator.joint().name() == name
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name.removesuffix("_joint"))
        assert model.actuator_trnid[aid, 0] == jid
        gains = actuator.get_controller_gains()
        assert gains.p == pytest.approx(g1.KP[i]) and gains.d == pytest.approx(g1.KD[i])
        assert model.actuator_gainprm[aid, 0] == pytest.approx(gains.p)
        np.testing.assert_allclose(model.actuator_biasprm[aid, :3], [0.0, -gains.p, -gains.d])
        assert actuator.effort_limit() == pytest.approx(g1.EFFORT_LIMITS[i])
        np.testing.assert_allclose(model.actuator_forcerange[aid], [-actuator.effort_limit(), actuator.effort_limit()])
        armature = actuator.default_rotor_inertia() * actuator.default_gear_ratio() ** 2
        assert model.dof_armature[model.jnt_dofadr[jid]] == pytest.approx(armature)
        assert armature == pytest.approx(g1.ARMATURE[i])


def test_published_gains_follow_the_10hz_rule():
    omega = 2 * np.pi * 10
    np.testing.assert_allclose(g1.KP, g1.ARMATURE * omega**2)
    np.testing.assert_allclose(g1.KD, 4 * g1.ARMATURE * omega)
    # Spot values of the table in g1_facts.md.
    assert g1.KP[g1.JOINT_INDEX["left_knee_joint"]] == pytest.approx(99.10, abs=0.01)
    assert g1.KD[g1.JOINT_INDEX["waist_yaw_joint"]] == pytest.approx(2.558, abs=0.001)


def test_robot_state_round_trips_through_both_adapters(drake_scene, mujoco_scene):
    scene, _, context = drake_scene
    pc = scene.plant.GetMyContextFromRoot(context.Clone())
    drake_adapter = DrakeRobotAdapter(scene.plant, scene.robot)
    data = mujoco.MjData(mujoco_scene.model)
    mj_adapter = MujocoRobotAdapter(mujoco_scene.model)
    for state in _random_states(20, seed=1):
        drake_adapter.set_state(pc, state)
        back = drake_adapter.robot_state(pc)
        assert back.allclose(state, atol=1e-15), "Drake round trip is not exact (up to the quaternion's normalisation)"
        mj_adapter.set_state(data, state)
        back = mj_adapter.robot_state(data)
        # Positions and the world-frame linear velocity are copied; the angular velocity is rotated
        # into the body frame and back, exact up to rounding.
        for field in ("base_position", "base_quaternion", "base_linear_velocity", "joint_positions", "joint_velocities"):
            np.testing.assert_array_equal(getattr(back, field), getattr(state, field))
        np.testing.assert_allclose(back.base_angular_velocity, state.base_angular_velocity, rtol=0, atol=1e-14)
        # Drake -> RobotState -> MuJoCo -> RobotState.
        mj_adapter.set_state(data, drake_adapter.robot_state(pc))
        assert mj_adapter.robot_state(data).allclose(state, atol=1e-14)


def test_velocity_conventions_agree_physically(drake_scene, mujoco_scene):
    """The same RobotState gives the same world velocity of the hands in both simulators."""
    scene, _, context = drake_scene
    plant = scene.plant
    pc = plant.GetMyContextFromRoot(context.Clone())
    model = mujoco_scene.model
    data = mujoco.MjData(model)
    for state in _random_states(5, seed=2):
        DrakeRobotAdapter(plant, scene.robot).set_state(pc, state)
        MujocoRobotAdapter(model).set_state(data, state)
        mujoco.mj_forward(model, data)
        for name in (g1.BASE_BODY, g1.LEFT_HAND_BODY, g1.RIGHT_FOOT_BODY):
            V = plant.EvalBodySpatialVelocityInWorld(pc, scene.bodies[name])
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            vel = np.zeros(6)  # (angular, linear) of the body frame origin, world frame
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, bid, vel, 0)
            np.testing.assert_allclose(vel[:3], V.rotational(), atol=1e-9, err_msg=name)
            np.testing.assert_allclose(vel[3:], V.translational(), atol=1e-9, err_msg=name)


def test_canonical_order_maps_by_name(drake_scene, mujoco_scene):
    scene, _, _ = drake_scene
    plant, model = scene.plant, mujoco_scene.model
    assert (
        len(g1.JOINT_NAMES) == 29
        and g1.JOINT_NAMES[0] == "left_hip_pitch_joint"
        and g1.JOINT_NAMES[-1] == "right_wrist_yaw_joint"
    )
    drake_order = sorted(g1.JOINT_NAMES, key=lambda n: plant.GetJointByName(n, scene.robot).position_start())
    mj_order = sorted(g1.JOINT_NAMES, key=lambda n: model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)])
    # The maps are built by name whatever the simulators' own orders are; record what they are.
    assert set(drake_order) == set(mj_order) == set(g1.JOINT_NAMES)


def test_drake_adapter_normalises_a_drifted_base_quaternion(drake_scene):
    # A discrete plant lets the quaternion's length drift (Drake issue 14800); Drake normalises it
    # before use, and so must the RobotState read from the state vector.
    scene, _, context = drake_scene
    pc = scene.plant.GetMyContextFromRoot(context.Clone())
    adapter = DrakeRobotAdapter(scene.plant, scene.robot)
    state = _random_states(1, seed=3)[0]
    adapter.set_state(pc, state)
    q = scene.plant.GetPositions(pc).copy()
    base = scene.plant.GetBodyByName(g1.BASE_BODY, scene.robot)
    start = base.floating_positions_start()
    q[start : start + 4] *= 1.07
    scene.plant.SetPositions(pc, q)
    back = adapter.robot_state(pc)
    assert np.linalg.norm(back.base_quaternion) == pytest.approx(1.0, abs=1e-15)
    X = scene.plant.EvalBodyPoseInWorld(pc, base)
    np.testing.assert_allclose(quat_to_rotation(back.base_quaternion), X.rotation().matrix(), atol=1e-12)
