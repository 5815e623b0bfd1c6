"""The G1 stands, and objects rest, in both simulators."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from oc_drake.adapters import MujocoRobotAdapter, mujoco_object_state
from oc_drake.demo import simulate_standing
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import SCENES_DIR, load_scene
from oc_drake.standing import StandingController, center_of_mass, double_support_torques, heading
from oc_drake.timing import SUBSTEPS


def _simulate_mujoco(spec, duration_s: float, controller: bool = True):
    scene = build_mujoco_model(spec)
    data = scene.make_data()
    adapter = MujocoRobotAdapter(scene.model)
    s0 = adapter.robot_state(data)
    core = StandingController(s0.joint_positions, s0.base_position, heading(s0))
    steps = int(round(duration_s / scene.model.opt.timestep))
    pelvis, objects = [], {o.name: [] for o in spec.movable_objects}
    for k in range(steps + 1):
        state = adapter.robot_state(data)
        if k % SUBSTEPS == 0:
            pelvis.append(state.base_position.copy())
            for name in objects:
                objects[name].append(mujoco_object_state(scene.model, data, name).position)
            if controller:
                data.ctrl[:] = core.targets(state)
        if k < steps:
            mujoco.mj_step(scene.model, data)
    return np.array(pelvis), {n: np.array(v) for n, v in objects.items()}


def test_g1_stands_5s_in_drake(default_spec):
    trace = simulate_standing(default_spec, duration_s=5.0)
    z = trace.pelvis_position[:, 2]
    assert trace.time[-1] == pytest.approx(5.0)
    assert np.max(np.abs(z - z[0])) < 0.03
    assert np.max(np.abs(trace.pelvis_position[:, :2] - trace.pelvis_position[0, :2])) < 0.03


def test_g1_stands_5s_in_mujoco(default_spec):
    pelvis, _ = _simulate_mujoco(default_spec, 5.0)
    assert len(pelvis) == 251
    assert np.max(np.abs(pelvis[:, 2] - pelvis[0, 2])) < 0.03
    assert np.max(np.abs(pelvis[:, :2] - pelvis[0, :2])) < 0.03


def test_plain_pd_without_balance_falls_in_mujoco(default_spec):
    """Why the standing controller exists: with the published gains alone the G1 falls (see standing.py)."""
    pelvis, _ = _simulate_mujoco(default_spec, 3.0, controller=False)
    assert np.max(np.abs(pelvis[:, 2] - pelvis[0, 2])) > 0.1


@pytest.mark.parametrize("scene_file", ["default.yaml", "box_on_table.yaml"])
def test_boxes_rest_in_both_simulators(scene_file):
    spec = load_scene(SCENES_DIR / scene_file)
    trace = simulate_standing(spec, duration_s=2.0)
    _, mj_objects = _simulate_mujoco(spec, 2.0)
    for name in ("box",):
        drake_drift = np.linalg.norm(trace.object_positions[name] - trace.object_positions[name][0], axis=1).max()
        mj_drift = np.linalg.norm(mj_objects[name] - mj_objects[name][0], axis=1).max()
        assert drake_drift < 1e-3, f"Drake: {name} drifted {drake_drift * 1000:.2f} mm"
        assert mj_drift < 1e-3, f"MuJoCo: {name} drifted {mj_drift * 1000:.2f} mm"


def test_feedforward_makes_the_pose_an_equilibrium_in_mujoco(default_spec):
    """The static torques cancel gravity: with them, joint accelerations at the start are near zero."""
    scene = build_mujoco_model(default_spec)
    data = scene.make_data()
    q0 = default_spec.robot.joint_vector()
    tau = double_support_torques(q0)
    data.ctrl[:] = q0 + tau / g1.KP
    for _ in range(40):  # let contact settle for 0.2 s
        mujoco.mj_step(scene.model, data)
    with_ff = np.abs(data.qvel[6:]).max()
    data2 = scene.make_data()
    data2.ctrl[:] = q0
    for _ in range(40):
        mujoco.mj_step(scene.model, data2)
    without_ff = np.abs(data2.qvel[6:]).max()
    assert with_ff < 0.25 * without_ff


def test_center_of_mass_matches_mujoco(default_spec, mujoco_scene):
    data = mujoco_scene.make_data()
    state = MujocoRobotAdapter(mujoco_scene.model).robot_state(data)
    pelvis = mujoco.mj_name2id(mujoco_scene.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    np.testing.assert_allclose(center_of_mass(state), data.subtree_com[pelvis], atol=1e-9)
