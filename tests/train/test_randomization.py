"""Domain randomization: the paper's ranges, their coverage, the MuJoCo writer and the push schedule."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from oc_drake.models import g1
from oc_drake.models.mujoco_builder import BASE_JOINT, build_mujoco_model
from oc_drake.models.scene import default_scene, load_scene
from train import randomization as dr

N = 20_000
KINDS = ("push", "kick", "relocate", "default")


@pytest.fixture(scope="module")
def draw():
    return dr.sample(dr.RandomizationConfig(), np.random.default_rng(0), N, n_robot_geoms=23, object_kinds=KINDS)


def assert_covers(values, low, high, name):
    """Inside [low, high], with the smallest and largest draws within 1 % of the width of the bounds."""
    values = np.asarray(values)
    width = high - low
    assert values.min() >= low and values.max() <= high, f"{name}: [{values.min()}, {values.max()}] leaves [{low}, {high}]"
    assert values.min() - low < 0.01 * width and high - values.max() < 0.01 * width, f"{name}: does not cover [{low}, {high}]"


def test_every_draw_stays_in_the_papers_range_and_covers_it(draw):
    s = draw
    # The paper's table, written out here (not read from the config).
    assert_covers(s.torso_com_offset[:, 0], -0.025, 0.025, "torso com x")
    assert_covers(s.torso_com_offset[:, 1:], -0.05, 0.05, "torso com y, z")
    assert_covers(s.encoder_bias, -0.01, 0.01, "encoder bias")
    assert_covers(s.default_joint_offset, -0.01, 0.01, "default joint offset")
    assert_covers(s.stiffness_scale, 0.75, 1.5, "stiffness scale")
    assert_covers(s.damping_scale, 0.75, 1.5, "damping scale")
    assert_covers(s.robot_static_friction, 0.3, 1.6, "robot static friction")
    assert_covers(s.robot_dynamic_friction, 0.3, 1.2, "robot dynamic friction")
    assert_covers(s.robot_restitution, 0.0, 0.5, "robot restitution")
    objects = {
        "push": (0.2, 0.4, 0.1, 0.3),
        "kick": (0.06, 0.12, 0.04, 0.08),
        "relocate": (0.5, 0.8, 0.4, 0.7),
        "default": (0.5, 0.8, 0.3, 0.6),
    }
    for m, kind in enumerate(KINDS):
        lo_s, hi_s, lo_d, hi_d = objects[kind]
        assert_covers(s.object_static_friction[:, m], lo_s, hi_s, f"{kind} static friction")
        assert_covers(s.object_dynamic_friction[:, m], lo_d, hi_d, f"{kind} dynamic friction")
    assert np.all(s.object_restitution == 0.0)
    assert_covers(s.object_mass_scale, 0.5, 1.5, "object mass scale")


def test_every_field_has_its_documented_shape(draw):
    s = draw
    J, G, M = 29, 23, 4
    shapes = {
        "torso_com_offset": (N, 3), "encoder_bias": (N, J), "default_joint_offset": (N, J), "stiffness_scale": (N, J),
        "damping_scale": (N, J), "robot_static_friction": (N, G), "robot_dynamic_friction": (N, G), "robot_friction": (N, G),
        "robot_restitution": (N, G), "object_static_friction": (N, M), "object_dynamic_friction": (N, M),
        "object_friction": (N, M), "object_restitution": (N, M), "object_mass_scale": (N, M),
    }  # fmt: skip
    assert {k: getattr(s, k).shape for k in shapes} == shapes
    assert s.num_worlds == N and s.object_kinds == KINDS


def test_the_gain_scale_is_log_uniform(draw):
    scales = np.concatenate([draw.stiffness_scale.ravel(), draw.damping_scale.ravel()])
    # log-uniform on [0.75, 1.5]: median sqrt(0.75 * 1.5) = 1.06066; P(s < 1) = ln(1 / 0.75) / ln 2 = 0.41504
    # (a uniform draw would give a median of 1.125 and P(s < 1) = 1/3).
    assert abs(np.median(scales) - math.sqrt(0.75 * 1.5)) < 0.003
    assert abs(np.mean(scales < 1.0) - 0.41504) < 0.003
    # Stiffness and damping are drawn apart.
    assert abs(np.corrcoef(draw.stiffness_scale.ravel(), draw.damping_scale.ravel())[0, 1]) < 0.01


def test_the_mujoco_friction_is_the_chosen_combination_of_static_and_dynamic(draw):
    np.testing.assert_allclose(draw.robot_friction, (draw.robot_static_friction + draw.robot_dynamic_friction) / 2)
    np.testing.assert_allclose(draw.object_friction, (draw.object_static_friction + draw.object_dynamic_friction) / 2)
    static = dr.sample(dr.RandomizationConfig(friction_combination="static"), np.random.default_rng(1), 10, n_robot_geoms=3)
    np.testing.assert_array_equal(static.robot_friction, static.robot_static_friction)


def test_one_generator_state_gives_one_sample():
    config = dr.RandomizationConfig()
    a = dr.sample(config, np.random.default_rng(7), 5, n_robot_geoms=4, object_kinds=("default",))
    b = dr.sample(config, np.random.default_rng(7), 5, n_robot_geoms=4, object_kinds=("default",))
    c = dr.sample(config, np.random.default_rng(8), 5, n_robot_geoms=4, object_kinds=("default",))
    np.testing.assert_array_equal(a.robot_friction, b.robot_friction)
    np.testing.assert_array_equal(a.object_mass_scale, b.object_mass_scale)
    assert not np.array_equal(a.robot_friction, c.robot_friction)


def test_object_task_kinds_of_the_skills():
    assert [dr.object_task_kind(s) for s in ("push-suitcase", "kick-ball", "relocate-ball", "carry-box", "slide-box")] == [
        "push", "kick", "relocate", "default", "default"
    ]  # fmt: skip
    with pytest.raises(ValueError, match="skill.*'juggle'"):
        dr.object_task_kind("juggle")


def test_config_and_sample_reject_bad_values_naming_the_field():
    with pytest.raises(ValueError, match="high must be >= low.*low=1.0, high=0.5"):
        dr.UniformRange(1.0, 0.5)
    with pytest.raises(ValueError, match="LogUniformRange.low.*0.0"):
        dr.LogUniformRange(0.0, 1.0)
    with pytest.raises(ValueError, match="robot_restitution.high.*1.2"):
        dr.RandomizationConfig(robot_restitution=dr.UniformRange(0.0, 1.2))
    with pytest.raises(ValueError, match="robot_friction.static.low.*-0.1"):
        dr.RandomizationConfig(robot_friction=dr.FrictionRanges(dr.UniformRange(-0.1, 1.0), dr.UniformRange(0.3, 1.2)))
    with pytest.raises(ValueError, match="friction_combination.*'max'"):
        dr.RandomizationConfig(friction_combination="max")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="object_kinds.*'sofa'"):
        dr.sample(dr.RandomizationConfig(), np.random.default_rng(0), 2, n_robot_geoms=1, object_kinds=("sofa",))
    with pytest.raises(ValueError, match="n_worlds.*0"):
        dr.sample(dr.RandomizationConfig(), np.random.default_rng(0), 0, n_robot_geoms=1)


def test_restitution_to_dampratio_by_hand():
    # e = 0 -> critical damping 1; e = 0.5: ln 0.5 = -0.693147, sqrt(pi^2 + 0.480453) = 3.217150 -> 0.215454
    np.testing.assert_allclose(dr.restitution_to_dampratio(np.array([0.0, 0.5])), [1.0, 0.2154537619662468], rtol=1e-12)
    with pytest.raises(ValueError, match="restitution"):
        dr.restitution_to_dampratio(1.0)


def bounce(restitution):
    """The largest upward / the impact speed of a 0.1 m ball dropped 0.4 m onto a plane in MuJoCo, with the mapped damping."""
    xml = """<mujoco><option timestep="0.005" integrator="implicitfast" cone="elliptic"/><worldbody>
      <geom type="plane" size="5 5 .1"/>
      <body pos="0 0 0.5"><freejoint/><geom name="ball" type="sphere" size="0.1" mass="1" priority="1"/></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    model.geom_solref[1, 1] = dr.restitution_to_dampratio(restitution)
    data = mujoco.MjData(model)
    impact, rebound = None, 0.0
    for _ in range(300):
        vz = data.qvel[2]
        mujoco.mj_step(model, data)
        if impact is None and data.ncon > 0:
            impact = -vz
        if impact is not None:
            rebound = max(rebound, data.qvel[2])
    assert impact is not None and impact > 2.0
    return rebound / impact


def test_the_mapped_damping_bounces_back_about_the_restitution_in_mujoco():
    # Measured: 0.50 for 0.5, 0.29 for 0.25; a critically damped contact (e = 0) still returns about 0.1.
    assert abs(bounce(0.5) - 0.5) < 0.03
    assert abs(bounce(0.25) - 0.25) < 0.06
    assert bounce(0.0) < bounce(0.25) < bounce(0.5)


# ---------------------------------------------------------------- the MuJoCo writer


@pytest.fixture(scope="module")
def table_scene():
    return build_mujoco_model(load_scene_named("box_on_table"))


def load_scene_named(name):
    from importlib.resources import files

    return load_scene(files("oc_drake.models") / "scenes" / f"{name}.yaml")


def array_fields(model):
    return {a: getattr(model, a) for a in dir(model) if not a.startswith("_") and isinstance(getattr(model, a, None), np.ndarray)}


def changed(before, after):
    a, b = array_fields(before), array_fields(after)
    return {k for k in a if not np.array_equal(a[k], b[k], equal_nan=True)}


def test_the_targets_are_the_robots_geoms_and_actuators(table_scene):
    model = table_scene.model
    t = dr.RandomizationTargets.from_model(model, ("box",))
    # The builder gives robot geoms contype 2 and everything else 1.
    assert set(t.robot_geoms.tolist()) == set(np.flatnonzero(model.geom_contype == 2).tolist())
    assert [model.actuator(int(a)).name + "_joint" for a in t.actuators] == list(g1.JOINT_NAMES)
    assert [model.geom(int(g)).name for g in t.object_geoms[0]] == ["box_0"]
    np.testing.assert_allclose(t.kp, g1.KP)
    np.testing.assert_allclose(t.kd, g1.KD)
    assert BASE_JOINT == dr.BASE_JOINT
    for body in ("torso_link", "pelvis"):  # robot bodies, with a hinge or the robot's own free joint
        with pytest.raises(ValueError, match=f"object_names.*'{body}'.*not a movable"):
            dr.RandomizationTargets.from_model(model, (body,))
    with pytest.raises(ValueError, match="object_names: no 'table'"):  # a static prop: geoms on the world body
        dr.RandomizationTargets.from_model(model, ("table",))


def test_apply_to_mujoco_changes_exactly_the_intended_fields(table_scene):
    pristine = table_scene.model
    t = dr.RandomizationTargets.from_model(pristine, ("box",))
    s = dr.sample(dr.RandomizationConfig(), np.random.default_rng(3), 3, n_robot_geoms=t.n_robot_geoms, object_kinds=("default",))
    model = copy.deepcopy(pristine)
    dr.apply_to_mujoco(model, s, 1, t, recompute_constants=False)
    assert changed(pristine, model) == {
        "body_ipos", "actuator_gainprm", "actuator_biasprm", "geom_friction", "geom_priority", "geom_solref", "body_mass", "body_inertia"
    }  # fmt: skip
    torso, box = pristine.body("torso_link").id, pristine.body("box").id
    # Rows: only the torso's centre of mass, only the box's mass and inertia.
    assert np.flatnonzero(np.any(model.body_ipos != pristine.body_ipos, axis=1)).tolist() == [torso]
    assert np.flatnonzero(model.body_mass != pristine.body_mass).tolist() == [box]
    assert np.flatnonzero(np.any(model.body_inertia != pristine.body_inertia, axis=1)).tolist() == [box]
    np.testing.assert_allclose(model.body_ipos[torso] - pristine.body_ipos[torso], s.torso_com_offset[1], atol=1e-15)
    # Columns: only the sliding friction, only the damping ratio; the floor and the table untouched.
    np.testing.assert_array_equal(model.geom_friction[:, 1:], pristine.geom_friction[:, 1:])
    np.testing.assert_array_equal(model.geom_solref[:, 0], pristine.geom_solref[:, 0])
    touched = set(t.robot_geoms.tolist()) | set(t.object_geoms[0].tolist())
    untouched = [g for g in range(pristine.ngeom) if g not in touched]
    assert {pristine.geom(g).name for g in untouched} == {"floor", "table_0"}
    for field in ("geom_friction", "geom_solref", "geom_priority"):
        np.testing.assert_array_equal(getattr(model, field)[untouched], getattr(pristine, field)[untouched])
    np.testing.assert_allclose(model.geom_friction[t.robot_geoms, 0], s.robot_friction[1])
    np.testing.assert_allclose(model.geom_friction[t.object_geoms[0], 0], s.object_friction[1, 0])
    assert set(model.geom_priority[t.robot_geoms].tolist()) == {1} and model.geom_priority[t.object_geoms[0]].tolist() == [2]
    np.testing.assert_allclose(model.geom_solref[t.object_geoms[0], 1], 1.0)  # restitution 0
    # The gains: the published kp, kd times the scales, in a position actuator's three numbers.
    kp, kd = g1.KP * s.stiffness_scale[1], g1.KD * s.damping_scale[1]
    np.testing.assert_allclose(model.actuator_gainprm[t.actuators, 0], kp, rtol=1e-12)
    np.testing.assert_allclose(model.actuator_biasprm[t.actuators, 1], -kp, rtol=1e-12)
    np.testing.assert_allclose(model.actuator_biasprm[t.actuators, 2], -kd, rtol=1e-12)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 1:], pristine.actuator_gainprm[:, 1:])


def test_the_objects_inertia_follows_its_scaled_mass(table_scene):
    pristine = table_scene.model
    t = dr.RandomizationTargets.from_model(pristine, ("box",))
    s = dr.sample(dr.RandomizationConfig(), np.random.default_rng(4), 2, n_robot_geoms=t.n_robot_geoms, object_kinds=("default",))
    model = copy.deepcopy(pristine)
    dr.apply_to_mujoco(model, s, 0, t, recompute_constants=False)
    box = pristine.body("box").id
    spec = load_scene_named("box_on_table").object("box")
    mass = spec.mass * s.object_mass_scale[0, 0]
    x, y, z = spec.size
    # A uniform box: m (y^2 + z^2) / 12, m (x^2 + z^2) / 12, m (x^2 + y^2) / 12.
    expected = np.sort([mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12])
    assert model.body_mass[box] == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(np.sort(model.body_inertia[box]), expected, rtol=1e-12)


def test_applying_again_does_not_compound(table_scene):
    pristine = table_scene.model
    t = dr.RandomizationTargets.from_model(pristine, ("box",))
    s = dr.sample(dr.RandomizationConfig(), np.random.default_rng(5), 3, n_robot_geoms=t.n_robot_geoms, object_kinds=("default",))
    twice, once = copy.deepcopy(pristine), copy.deepcopy(pristine)
    dr.apply_to_mujoco(twice, s, 0, t)
    dr.apply_to_mujoco(twice, s, 2, t)
    dr.apply_to_mujoco(once, s, 2, t)
    assert changed(once, twice) == set()


def test_recompute_constants_updates_what_mujoco_derives_from_the_masses(table_scene):
    pristine = table_scene.model
    t = dr.RandomizationTargets.from_model(pristine, ("box",))
    s = dr.sample(dr.RandomizationConfig(), np.random.default_rng(6), 1, n_robot_geoms=t.n_robot_geoms, object_kinds=("default",))
    model = copy.deepcopy(pristine)
    dr.apply_to_mujoco(model, s, 0, t)
    assert model.body_subtreemass[0] == pytest.approx(model.body_mass.sum(), rel=1e-12)
    assert model.body_subtreemass[0] != pytest.approx(pristine.body_subtreemass[0], rel=1e-6)


def test_apply_rejects_a_sample_for_another_model(table_scene):
    t = dr.RandomizationTargets.from_model(table_scene.model, ("box",))
    s = dr.sample(dr.RandomizationConfig(), np.random.default_rng(0), 2, n_robot_geoms=3, object_kinds=("default",))
    with pytest.raises(ValueError, match="robot_friction.*3 robot geoms"):
        dr.apply_to_mujoco(copy.deepcopy(table_scene.model), s, 0, t)
    ok = dr.sample(
        dr.RandomizationConfig(), np.random.default_rng(0), 2, n_robot_geoms=t.n_robot_geoms, object_kinds=("default",)
    )
    with pytest.raises(ValueError, match="world.*2"):
        dr.apply_to_mujoco(copy.deepcopy(table_scene.model), ok, 2, t)


def test_the_written_object_friction_is_the_one_in_force_on_the_floor():
    """A box sliding on the 0.8 floor slows at mu g with the object's drawn mu (the priority makes it count)."""
    scene = build_mujoco_model(default_scene())
    model = scene.model
    t = dr.RandomizationTargets.from_model(model, ("box",))
    config = dr.RandomizationConfig(
        object_friction=dr.ObjectFrictionRanges(push=dr.FrictionRanges(dr.UniformRange(0.3, 0.3), dr.UniformRange(0.3, 0.3)))
    )
    s = dr.sample(config, np.random.default_rng(0), 1, n_robot_geoms=t.n_robot_geoms, object_kinds=("push",))
    dr.apply_to_mujoco(model, s, 0, t)
    data = scene.make_data()
    adr = model.jnt_dofadr[model.joint("box").id]
    data.qvel[adr] = 2.0  # along +x, away from the robot
    for _ in range(10):  # 0.05 s to settle into the contact
        mujoco.mj_step(model, data)
    v0 = data.qvel[adr]
    for _ in range(40):  # 0.2 s
        mujoco.mj_step(model, data)
    deceleration = (v0 - data.qvel[adr]) / 0.2
    assert deceleration == pytest.approx(0.3 * 9.81, rel=0.1)  # the floor's 0.8 would give 7.8 m/s^2


# ---------------------------------------------------------------- pushes


def test_pushes_come_every_one_to_three_seconds_with_the_papers_velocities():
    config = dr.RandomizationConfig()
    rng = np.random.default_rng(9)
    n, dt = 200, 0.02
    schedule = dr.start_push_schedule(config, rng, n)
    assert np.all((schedule.next_push_time_s >= 1.0) & (schedule.next_push_time_s <= 3.0))
    last = np.zeros(n)
    intervals, velocities = [], []
    for k in range(1, 3001):  # 60 s at 50 Hz
        step = dr.push_step(config, schedule, k * dt, rng)
        assert np.all(step.velocity[~step.pushed] == 0.0)
        intervals.append((k * dt - last)[step.pushed])
        velocities.append(step.velocity[step.pushed])
        last = np.where(step.pushed, k * dt, last)
        schedule = step.schedule
    first = np.concatenate(intervals)
    v = np.concatenate(velocities)
    # A push lands on the first tick at or after its time: intervals in [1, 3 + one tick).
    assert first.min() >= 1.0 - 1e-9 and first.max() < 3.0 + dt + 1e-9
    assert_covers(v[:, :2], -0.5, 0.5, "push v_xy")
    assert_covers(v[:, 2], -0.2, 0.2, "push v_z")
    # About one push every 2 s on average: 60 s x 200 worlds / 2.01 s (the mean interval plus half a tick).
    assert abs(len(v) - 60 * n / 2.01) < 0.05 * 60 * n / 2


def test_the_push_schedule_is_a_function_of_time_and_generator_state():
    config = dr.RandomizationConfig()
    schedule = dr.PushSchedule(next_push_time_s=np.array([0.5, 1.0, 2.0]))
    a = dr.push_step(config, schedule, 1.0, np.random.default_rng(11))
    b = dr.push_step(config, schedule, 1.0, np.random.default_rng(11))
    assert a.pushed.tolist() == [True, True, False]
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.schedule.next_push_time_s, b.schedule.next_push_time_s)
    assert a.schedule.next_push_time_s[2] == 2.0 and np.all(
        (a.schedule.next_push_time_s[:2] >= 2.0) & (a.schedule.next_push_time_s[:2] <= 4.0)
    )
    restarted = dr.restart_pushes(config, a.schedule, np.array([False, False, True]), np.random.default_rng(0), 10.0)
    assert restarted.next_push_time_s[:2].tolist() == a.schedule.next_push_time_s[:2].tolist()
    assert 11.0 <= restarted.next_push_time_s[2] <= 13.0


def test_apply_push_adds_the_velocity_to_the_pelvis():
    scene = build_mujoco_model(default_scene())
    model, data = scene.model, scene.make_data()
    t = dr.RandomizationTargets.from_model(model)
    before = data.qvel.copy()
    dr.apply_push(data, t, np.array([0.3, -0.2, 0.1]))
    delta = data.qvel - before
    np.testing.assert_allclose(delta[:3], [0.3, -0.2, 0.1])
    assert np.all(delta[3:] == 0.0)
    # The pelvis origin's world velocity changes by exactly the push (MuJoCo's own velocity query).
    mujoco.mj_forward(model, data)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body("pelvis").id, vel, 0)
    data.qvel[:] = before
    mujoco.mj_forward(model, data)
    vel0 = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body("pelvis").id, vel0, 0)
    np.testing.assert_allclose(vel[3:] - vel0[3:], [0.3, -0.2, 0.1], atol=1e-12)
