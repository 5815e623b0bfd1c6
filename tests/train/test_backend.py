"""`train.env.backend`: the CPU backend against MuJoCo's own ``mj_step`` / ``mj_forward`` on one ``MjData``."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from oc_drake.actions import absolute_targets
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import default_scene, scene_from_dict
from oc_drake.planning.scenarios import random_scenario
from train.env.backend import (
    CONTACT_BODIES,
    TRACKED_BODIES,
    CpuBackend,
    StructureError,
    add_env_sensors,
    group_by_structure,
)

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


@pytest.fixture(scope="module")
def scene():
    return add_env_sensors(build_mujoco_model(default_scene()))


def _distinct_states(scene, n, rng):
    """n initial states, each a little off the standing pose in its own way (joints, base, box, velocities)."""
    d = scene.make_data()
    qpos = np.tile(d.qpos, (n, 1))
    qvel = np.zeros((n, scene.model.nv))
    for i in range(n):
        qpos[i, 7:36] += rng.uniform(-0.05, 0.05, 29)
        qpos[i, 0:2] += rng.uniform(-0.2, 0.2, 2)
        qpos[i, 36:38] += rng.uniform(-0.1, 0.1, 2)
        qvel[i, :35] = rng.normal(0.0, 0.2, 35)
    return qpos, qvel


def _mj_steps(scene, qpos, qvel, ctrl, steps, xfrc=None):
    """The same world stepped by plain mj_step (rollout's semantics: a zero warm start at the start)."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    d.ctrl[:] = ctrl
    if xfrc is not None:
        d.xfrc_applied[:] = xfrc
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return d


def test_state_round_trip_with_distinct_values(scene):
    rng = np.random.default_rng(1)
    backend = CpuBackend([scene] * 3, threads=0)
    qpos = rng.normal(size=(3, scene.model.nq))
    qvel = rng.normal(size=(3, scene.model.nv))
    backend.reset(np.arange(3), qpos, qvel)
    np.testing.assert_array_equal(backend.qpos(), qpos)
    np.testing.assert_array_equal(backend.qvel(), qvel)
    # The state vector's layout is MuJoCo's: mj_setState of a row gives those qpos and qvel.
    d = mujoco.MjData(scene.model)
    for i in range(3):
        mujoco.mj_setState(scene.model, d, backend.state()[i], FULL)
        np.testing.assert_array_equal(d.qpos, qpos[i])
        np.testing.assert_array_equal(d.qvel, qvel[i])
        assert d.time == 0.0
    # A subset reset leaves the other worlds alone; set_qvel changes velocities only.
    backend.reset(np.array([1]), qpos[:1] + 1.0, qvel[:1] + 1.0)
    np.testing.assert_array_equal(backend.qpos()[[0, 2]], qpos[[0, 2]])
    np.testing.assert_array_equal(backend.qpos()[1], qpos[0] + 1.0)
    backend.set_qvel(np.array([2]), qvel[:1] * 3.0)
    np.testing.assert_array_equal(backend.qvel()[2], qvel[0] * 3.0)
    np.testing.assert_array_equal(backend.qpos()[2], qpos[2])
    with pytest.raises(ValueError, match="qpos"):
        backend.reset(np.array([0]), qpos, qvel[:1])
    with pytest.raises(IndexError, match="worlds"):
        backend.reset(np.array([3]), qpos[:1], qvel[:1])


def test_step_matches_mj_step_and_readings_match_mujoco(scene):
    rng = np.random.default_rng(2)
    n = 4
    qpos, qvel = _distinct_states(scene, n, rng)
    ctrl = np.stack([absolute_targets(rng.normal(0, 0.3, 29)) for _ in range(n)])
    d0 = scene.make_data()  # world 3: the scene's standing start, its controls the standing pose
    qpos[3], qvel[3], ctrl[3] = d0.qpos, 0.0, d0.ctrl
    backend = CpuBackend([scene] * n, threads=2)
    backend.reset(np.arange(n), qpos, qvel)
    backend.step(ctrl, 4)
    p, R = backend.body_poses()
    ids = [mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in TRACKED_BODIES]
    for i in range(n):
        d = _mj_steps(scene, qpos[i], qvel[i], ctrl[i], 4)
        np.testing.assert_allclose(backend.qpos()[i], d.qpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(backend.qvel()[i], d.qvel, rtol=0, atol=1e-10)
        # actuator forces of the last physics step, canonical order
        np.testing.assert_allclose(backend.actuator_force()[i], d.actuator_force[scene.actuator_order], atol=1e-9)
        # contact flags from MuJoCo's contact list of that step (geom -> body)
        touching = {int(scene.model.geom_bodyid[c.geom[k]]) for c in d.contact[: d.ncon] for k in range(2)}
        expected = [float(mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) in touching) for b in CONTACT_BODIES]
        np.testing.assert_array_equal(backend.contacts()[i], expected)
        # body poses at the state now: mj_forward of the new qpos
        mujoco.mj_forward(scene.model, d)
        np.testing.assert_allclose(p[i], d.xpos[ids], atol=1e-12)
        np.testing.assert_allclose(R[i], d.xmat[ids].reshape(-1, 3, 3), atol=1e-12)
    # standing on the floor: feet in contact, hands free
    np.testing.assert_array_equal(backend.contacts()[3], [0.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(backend.object_poses()[:, 0], backend.qpos()[:, 36:43])


def test_results_do_not_depend_on_the_thread_count(scene):
    rng = np.random.default_rng(3)
    qpos, qvel = _distinct_states(scene, 5, rng)
    ctrl = np.stack([absolute_targets(rng.normal(0, 0.5, 29)) for _ in range(5)])
    out = []
    for threads in (0, 2):
        b = CpuBackend([scene] * 5, threads=threads)
        b.reset(np.arange(5), qpos, qvel)
        for _ in range(3):
            b.step(ctrl, 4)
        out.append(b.state())
        b.close()
    np.testing.assert_array_equal(out[0], out[1])


def test_wrench_matches_xfrc_applied(scene):
    rng = np.random.default_rng(4)
    qpos, qvel = _distinct_states(scene, 2, rng)
    ctrl = np.tile(scene.make_data().ctrl, (2, 1))
    wrench = rng.normal(0, 20.0, (2, 2, 6))
    backend = CpuBackend([scene] * 2, threads=2)
    backend.reset(np.arange(2), qpos, qvel)
    seen = []

    def fn(substep, q, v):
        seen.append((substep, q.copy()))
        return wrench

    backend.step(ctrl, 4, fn)
    assert [s for s, _ in seen] == [0, 1, 2, 3]
    np.testing.assert_array_equal(seen[0][1], qpos)
    ids = [mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("pelvis", "torso_link")]
    for i in range(2):
        xfrc = np.zeros((scene.model.nbody, 6))
        xfrc[ids] = wrench[i]
        m = scene.model
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], ctrl[i]
        for _ in range(4):
            d.qacc_warmstart[:] = 0.0  # one rollout call per physics step: each starts cold
            d.xfrc_applied[:] = xfrc
            mujoco.mj_step(m, d)
        np.testing.assert_allclose(backend.qpos()[i], d.qpos, atol=1e-12)
    free = CpuBackend([scene] * 2, threads=0)
    free.reset(np.arange(2), qpos, qvel)
    free.step(ctrl, 4)
    assert np.abs(free.qpos() - backend.qpos()).max() > 1e-6  # the wrench did something


def test_per_world_model_fields(scene):
    d = scene.make_data()
    backend = CpuBackend([scene] * 2, threads=0)
    qpos, qvel = np.tile(d.qpos, (2, 1)), np.zeros((2, scene.model.nv))
    qvel[:, 0] = 1.0  # sliding forward: friction decides how far
    backend.reset(np.arange(2), qpos, qvel)
    friction = backend.model_field("geom_friction")
    assert friction.shape == (2, scene.model.ngeom, 3)
    np.testing.assert_array_equal(friction[1], scene.model.geom_friction)
    friction[1, :, 0] = 0.05
    backend.set_model_field("geom_friction", friction[1:], np.array([1]))
    np.testing.assert_array_equal(backend.model_field("geom_friction")[0], scene.model.geom_friction)
    np.testing.assert_array_equal(backend.model_field("geom_friction")[1, :, 0], 0.05)
    assert scene.model.geom_friction[0, 0] != 0.05  # the template is untouched
    ctrl = np.tile(d.ctrl, (2, 1))
    for _ in range(10):
        backend.step(ctrl, 4)
    # world 1 runs on its own model: it equals mj_step of a model with that friction
    m1 = backend.world_model(1)
    d1 = mujoco.MjData(m1)
    d1.qpos[:], d1.qvel[:], d1.ctrl[:] = qpos[1], qvel[1], ctrl[1]
    d0 = mujoco.MjData(scene.model)
    d0.qpos[:], d0.qvel[:], d0.ctrl[:] = qpos[0], qvel[0], ctrl[0]
    for _ in range(10):
        d1.qacc_warmstart[:] = 0.0
        d0.qacc_warmstart[:] = 0.0
        for _ in range(4):
            mujoco.mj_step(m1, d1)
            mujoco.mj_step(scene.model, d0)
    np.testing.assert_allclose(backend.qpos()[1], d1.qpos, atol=1e-12)
    np.testing.assert_allclose(backend.qpos()[0], d0.qpos, atol=1e-12)
    assert np.abs(d1.qpos[:3] - d0.qpos[:3]).max() > 1e-4
    with pytest.raises(KeyError, match="not_a_field"):
        backend.set_model_field("not_a_field", np.zeros((1, 1)), np.array([0]))
    with pytest.raises(ValueError, match="geom_friction"):
        backend.set_model_field("geom_friction", np.zeros((1, 2)), np.array([0]))


def test_structure_groups():
    with_table = random_scenario("carry-box", 3)[0]  # seed 3 puts the box on a table
    plain = random_scenario("carry-box", 0)[0]
    assert any(o.kind == "table" for o in with_table.objects) and not any(o.kind == "table" for o in plain.objects)
    other_box = scene_from_dict(
        {
            "objects": [
                {"name": "box", "kind": "box", "size": [0.2, 0.3, 0.25], "mass": 3.0, "pose": {"position": [0.9, 0.1, 0.125]}}
            ]
        }
    )
    scenes = [build_mujoco_model(s) for s in (plain, with_table, other_box)]
    assert group_by_structure(scenes) == [[0, 2], [1]]
    with pytest.raises(StructureError, match=r"scenes\[1\]"):
        CpuBackend(scenes, threads=0)
    # same structure, other parameters: one backend, each world its own model
    backend = CpuBackend([scenes[0], scenes[2]], threads=0)
    masses = backend.model_field("body_mass")
    box = mujoco.mj_name2id(backend.template.model, mujoco.mjtObj.mjOBJ_BODY, "box")
    assert masses[1, box] == 3.0 and masses[0, box] == plain.object("box").mass
    assert g1.NUM_JOINTS == backend.layout.nu


@pytest.mark.parametrize("with_wrench", [False, True])
def test_first_ctrl_holds_for_the_first_physics_step_only(scene, with_wrench):
    rng = np.random.default_rng(6)
    qpos, qvel = _distinct_states(scene, 2, rng)
    first = np.stack([absolute_targets(rng.normal(0, 0.3, 29)) for _ in range(2)])
    ctrl = np.stack([absolute_targets(rng.normal(0, 0.3, 29)) for _ in range(2)])
    wrench = rng.normal(0, 10.0, (2, 2, 6)) if with_wrench else None
    backend = CpuBackend([scene] * 2, threads=0)
    backend.reset(np.arange(2), qpos, qvel)
    backend.step(ctrl, 4, (lambda s, q, v: wrench) if with_wrench else None, first_ctrl=first)
    ids = [mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("pelvis", "torso_link")]
    m = scene.model
    for i in range(2):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        for s in range(4):
            d.ctrl[:] = first[i] if s == 0 else ctrl[i]
            if with_wrench:
                d.qacc_warmstart[:] = 0.0
                d.xfrc_applied[ids] = wrench[i]
            mujoco.mj_step(m, d)
        np.testing.assert_allclose(backend.qpos()[i], d.qpos, atol=1e-12)
    held = CpuBackend([scene] * 2, threads=0)
    held.reset(np.arange(2), qpos, qvel)
    held.step(ctrl, 4, (lambda s, q, v: wrench) if with_wrench else None)
    assert np.abs(held.qpos() - backend.qpos()).max() > 1e-6  # the first step's targets mattered


def test_a_world_takes_another_scene_of_the_structure_and_refuses_another_structure():
    plain = random_scenario("carry-box", 0)[0]
    other_box = scene_from_dict(
        {
            "objects": [
                {"name": "box", "kind": "box", "size": [0.2, 0.3, 0.25], "mass": 3.0, "pose": {"position": [0.9, 0.1, 0.125]}}
            ]
        }
    )
    with_table = random_scenario("carry-box", 3)[0]
    a, b, t = (build_mujoco_model(s) for s in (plain, other_box, with_table))
    backend = CpuBackend([a, a], threads=0)
    box = mujoco.mj_name2id(backend.template.model, mujoco.mjtObj.mjOBJ_BODY, "box")
    backend.set_world_scenes(np.array([1]), [b])
    assert backend.world_scene(1).scene is other_box and backend.world_scene(0).scene is plain
    np.testing.assert_array_equal(backend.model_field("body_mass")[:, box], [plain.object("box").mass, 3.0])
    geom = int(np.flatnonzero(backend.template.model.geom_bodyid == box)[0])
    np.testing.assert_allclose(backend.model_field("geom_size")[1, geom], [0.1, 0.15, 0.125])
    # world 1 now steps exactly as a backend built from the other scene
    fresh = CpuBackend([b], threads=0)
    q, v = fresh.qpos().copy(), fresh.qvel().copy()
    backend.reset(np.array([1]), q, v)
    ctrl = np.tile(b.make_data().ctrl, (2, 1))
    backend.step(ctrl, 4)
    fresh.step(ctrl[:1], 4)
    np.testing.assert_array_equal(backend.qpos()[1], fresh.qpos()[0])
    with pytest.raises(StructureError, match="table"):
        backend.set_world_scenes(np.array([0]), [t])
