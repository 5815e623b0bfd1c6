"""Rolling resistance (`oc_drake.rolling`): the model, and a ball rolled on the floor of Drake and of MuJoCo.

Both simulators decelerate a rolling ball as the model says (``5 C_rr g / 7``), where Drake's point
contact alone would let it roll on at constant speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.planning.scenarios import random_scenario
from oc_drake.rolling import (
    GRAVITY,
    ROLLING_RESISTANCE,
    SPEED_EPS_M_S,
    mujoco_rolling_friction,
    rolling_resistance_force,
)

SPEED = 1.5
ROLL_S = 2.0
DECELERATION = 5 * ROLLING_RESISTANCE * GRAVITY / 7
EXPECTED_M = SPEED * ROLL_S - 0.5 * DECELERATION * ROLL_S**2  # 2.30 m (4.3 s to rest)


def test_the_force_opposes_the_horizontal_velocity_on_the_floor_only():
    f = rolling_resistance_force([1.0, 2.0, 0.11], [0.3, -0.4, 0.2], 0.11, 0.45)
    np.testing.assert_allclose(f, [-0.6 * ROLLING_RESISTANCE * 0.45 * GRAVITY, 0.8 * ROLLING_RESISTANCE * 0.45 * GRAVITY, 0.0])
    np.testing.assert_array_equal(rolling_resistance_force([0, 0, 0.2], [1.0, 0, 0], 0.11, 0.45), np.zeros(3))  # in the air
    slow = rolling_resistance_force([0, 0, 0.11], [SPEED_EPS_M_S / 4, 0, 0], 0.11, 0.45)
    assert slow[0] == pytest.approx(-ROLLING_RESISTANCE * 0.45 * GRAVITY / 4)
    np.testing.assert_array_equal(rolling_resistance_force([0, 0, 0.11], [0, 0, 0], 0.11, 0.45), np.zeros(3))
    assert mujoco_rolling_friction(0.11) == pytest.approx(ROLLING_RESISTANCE * 0.11)
    with pytest.raises(ValueError, match="radius"):
        mujoco_rolling_friction(-1.0)


def _ball_scene():
    scene, _ = random_scenario("kick-ball", 0)
    (ball,) = [o for o in scene.movable_objects if o.kind == "ball"]
    return scene, ball


def _start(ball) -> tuple[np.ndarray, np.ndarray]:
    """The ball on the floor where the scene has it (the tests move it 3 m further along x, clear of the robot), and
    its spin for rolling along x at SPEED without slipping."""
    p = np.array([ball.pose.position[0], ball.pose.position[1], ball.size[0]])
    return p, np.array([0.0, SPEED / ball.size[0], 0.0])


def _drake_ball(scene, ball, position: np.ndarray, angular: np.ndarray, linear: np.ndarray, *, resist: bool, tables=None):  # type: ignore[no-untyped-def]
    """A Drake simulator of ``scene`` (with `RollingResistance` on the ball when ``resist``), the ball set at
    ``position`` moving at ``angular``, ``linear`` (world); returns (simulator, plant, context, body)."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import Simulator

    from oc_drake.models.drake_builder import build_drake_scene
    from oc_drake.systems.rolling_resistance import RollingResistance

    drake = build_drake_scene(scene, visual=False)
    plant = drake.plant
    if resist:
        rolling = drake.builder.AddSystem(
            RollingResistance(
                plant=plant, balls={ball.name: (drake.objects[ball.name], ball.size[0], ball.mass)}, fixed_boxes=tables
            )
        )
        drake.builder.Connect(plant.get_body_poses_output_port(), rolling.body_poses_input)
        drake.builder.Connect(plant.get_body_spatial_velocities_output_port(), rolling.body_velocities_input)
        drake.builder.Connect(rolling.forces_output, plant.get_applied_spatial_force_input_port())
    simulator = Simulator(drake.builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    drake.set_initial_state(context)
    body = drake.objects[ball.name]
    plant.SetFreeBodyPose(context, body, RigidTransform(position))
    plant.SetFreeBodySpatialVelocity(context, body, SpatialVelocity(angular, linear))
    return simulator, plant, context, body


def _mujoco_ball(scene, ball, position: np.ndarray, angular: np.ndarray, linear: np.ndarray):  # type: ignore[no-untyped-def]
    """A MuJoCo model and data of ``scene``, the ball set at ``position`` moving at ``angular``, ``linear`` (world; the
    free joint's angular velocity is in the ball's frame, here the world's); returns (model, data, qpos address)."""
    import mujoco

    from oc_drake.models.mujoco_builder import build_mujoco_model, set_mujoco_initial_state

    built = build_mujoco_model(scene)
    model, data = built.model, mujoco.MjData(built.model)
    set_mujoco_initial_state(built, data)
    joint = model.joint(ball.name)
    qa, va = joint.qposadr[0], joint.dofadr[0]
    data.qpos[qa : qa + 3] = position
    data.qpos[qa + 3 : qa + 7] = [1.0, 0.0, 0.0, 0.0]
    data.qvel[va : va + 3] = linear
    data.qvel[va + 3 : va + 6] = angular
    mujoco.mj_forward(model, data)
    return model, data, qa


def test_a_ball_rolled_in_drake_slows_as_the_model_says():
    scene, ball = _ball_scene()
    p0, w0 = _start(ball)
    travelled = {}
    for resist in (True, False):
        simulator, plant, context, body = _drake_ball(
            scene, ball, p0 + np.array([3.0, 0.0, 0.0]), w0, np.array([SPEED, 0.0, 0.0]), resist=resist
        )
        start = plant.EvalBodyPoseInWorld(context, body).translation().copy()
        simulator.AdvanceTo(ROLL_S)
        travelled[resist] = float(plant.EvalBodyPoseInWorld(context, body).translation()[0] - start[0])
    assert travelled[True] == pytest.approx(EXPECTED_M, rel=0.02)  # measured 2.297 m against 2.299
    assert travelled[False] == pytest.approx(SPEED * ROLL_S, rel=0.05)  # point contact alone: no resistance at all


def test_a_ball_rolled_in_mujoco_slows_as_in_drake():
    import mujoco

    scene, ball = _ball_scene()
    p0, w0 = _start(ball)
    model, data, qa = _mujoco_ball(scene, ball, p0 + np.array([3.0, 0.0, 0.0]), w0, np.array([SPEED, 0.0, 0.0]))
    start = data.qpos[qa]
    while data.time < ROLL_S - 1e-9:
        mujoco.mj_step(model, data)
    assert data.qpos[qa] - start == pytest.approx(EXPECTED_M, rel=0.02)  # measured 2.299 m


SPIN = 3.0
"""rad/s about z: what a kick left a ball with in Drake (it spun on for minutes without the torque)."""


def test_the_spin_torque_opposes_the_spin_about_z_on_the_floor_only():
    from oc_drake.rolling import SPIN_EPS_RAD_S, TORSIONAL_FRICTION_M, spin_resistance_torque

    full = TORSIONAL_FRICTION_M * 0.45 * GRAVITY
    np.testing.assert_allclose(spin_resistance_torque([0, 0, 0.11], [0.3, 0.2, 2.0], 0.11, 0.45), [0, 0, -full])
    slow = spin_resistance_torque([0, 0, 0.11], [0, 0, -SPIN_EPS_RAD_S / 2], 0.11, 0.45)
    assert slow[2] == pytest.approx(full / 2)
    np.testing.assert_array_equal(spin_resistance_torque([0, 0, 0.3], [0, 0, 2.0], 0.11, 0.45), np.zeros(3))  # in the air


def _spin_decay_time(speeds: list[tuple[float, float]]) -> float:
    """The first time (s) the ball's spin about z falls below a tenth of `SPIN`, from (time, spin) samples."""
    return next(t for t, w in speeds if abs(w) < SPIN / 10)


def test_a_ball_spun_on_the_floor_stops_alike_in_drake_and_in_mujoco():
    import mujoco

    from oc_drake.rolling import TORSIONAL_FRICTION_M

    scene, ball = _ball_scene()
    p0, _ = _start(ball)
    p0 = p0 + np.array([3.0, 0.0, 0.0])
    # The model: torque mu_t m g against I = 2/5 m r^2, a constant deceleration to rest.
    expected = SPIN * 0.9 / (TORSIONAL_FRICTION_M * GRAVITY / (0.4 * ball.size[0] ** 2))
    decay = {}
    for resist in (True, False):
        simulator, plant, context, body = _drake_ball(scene, ball, p0, np.array([0.0, 0.0, SPIN]), np.zeros(3), resist=resist)
        samples = []
        for t in np.arange(0.05, 2.0, 0.05):
            simulator.AdvanceTo(t)
            samples.append((t, float(plant.EvalBodySpatialVelocityInWorld(context, body).rotational()[2])))
        decay[resist] = samples
    assert _spin_decay_time(decay[True]) == pytest.approx(expected, abs=0.1)
    assert abs(decay[False][-1][1]) > SPIN * 0.9  # point contact alone: the spin goes on
    model, data, qa = _mujoco_ball(scene, ball, p0, np.array([0.0, 0.0, SPIN]), np.zeros(3))
    va = model.joint(ball.name).dofadr[0]
    samples = []
    while data.time < 2.0 - 1e-9:
        mujoco.mj_step(model, data)
        if abs(data.time / 0.05 - round(data.time / 0.05)) < 1e-6:
            samples.append((data.time, float(data.qvel[va + 5])))
    assert _spin_decay_time(samples) == pytest.approx(_spin_decay_time(decay[True]), abs=0.15)


def test_surface_under_finds_the_level_top_a_ball_rests_on():
    from oc_drake.rolling import surface_under
    from oc_drake.spatial import quat_to_rotation, yaw_quaternion

    r = 0.14
    box = (np.array([1.0, 0.0, 0.225]), quat_to_rotation(yaw_quaternion(0.7)), np.array([0.25, 0.15, 0.225]))
    assert surface_under([1.0, 0.05, 0.45 + r], r, [box]) == pytest.approx(0.45)
    assert surface_under([1.0, 0.05, 0.45 + r + 0.02], r, [box]) == 0.0  # above it, in the air
    assert surface_under([1.5, 0.5, r], r, [box]) == 0.0  # on the floor beside it
    tipped = (box[0], quat_to_rotation(np.array([np.cos(0.2), np.sin(0.2), 0.0, 0.0])), box[2])  # rolled 23 degrees
    assert surface_under([1.0, 0.05, 0.45 + r], r, [tipped]) == 0.0
    on_side = (np.array([1.0, 0.0, 0.15]), quat_to_rotation(np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])), box[2])
    assert surface_under([1.0, 0.1, 0.3 + r], r, [on_side]) == pytest.approx(0.3)  # its y face up, 0.3 m high


def test_a_ball_rolled_across_a_table_slows_alike_in_drake_and_in_mujoco():
    # A ball put onto a pushed box (push-relocate) rolled off it at 0.1 m/s: the resistance applied on the
    # floor alone. MuJoCo's condim 6 contact resists on every contact of the ball; Drake now does on a box's top.
    import mujoco

    from oc_drake.models.scene import scene_from_dict

    _, ball = _ball_scene()
    r = ball.size[0]
    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": 0.0},
            "objects": [
                {"name": "table", "kind": "table", "size": [3.0, 1.0, 0.4], "pose": {"position": [4.0, 0.0, 0.2]}},
                {"name": ball.name, "kind": "ball", "size": [r], "mass": ball.mass, "pose": {"position": [2.8, 0.0, 0.4 + r]}},
            ],
        }
    )
    (ball,) = [o for o in scene.movable_objects if o.kind == "ball"]
    table = scene.object("table")
    tables = [(np.asarray(table.pose.position), np.asarray(table.pose.rotation), np.asarray(table.half_extents))]
    p0, w0 = np.array([2.8, 0.0, 0.4 + r]), np.array([0.0, SPEED / r, 0.0])
    travelled = {}
    for resist in (True, False):
        simulator, plant, context, body = _drake_ball(
            scene, ball, p0, w0, np.array([SPEED, 0.0, 0.0]), resist=True, tables=tables if resist else None
        )
        simulator.AdvanceTo(ROLL_S)
        travelled[resist] = float(plant.EvalBodyPoseInWorld(context, body).translation()[0] - p0[0])
    assert travelled[True] == pytest.approx(EXPECTED_M, rel=0.03)
    assert travelled[False] == pytest.approx(SPEED * ROLL_S, rel=0.05)  # the floor's resistance alone: none up here
    model, data, qa = _mujoco_ball(scene, ball, p0, w0, np.array([SPEED, 0.0, 0.0]))
    while data.time < ROLL_S - 1e-9:
        mujoco.mj_step(model, data)
    assert data.qpos[qa] - p0[0] == pytest.approx(travelled[True], rel=0.03)
