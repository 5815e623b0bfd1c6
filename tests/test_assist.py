"""The assisted executor's core: statics, the pelvis servo, the grip, the servo targets, the stored layouts."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from oc_drake.assist import (
    ARM_JOINTS,
    PALM_JOINTS,
    AssistedController,
    AssistGains,
    AssistOutput,
    ServoCommand,
    combined_friction,
    joint_servo_targets,
    pelvis_wrench,
)
from oc_drake.models import g1
from oc_drake.reference import Keyframe, Phase, build_reference
from oc_drake.spatial import axis_angle_to_rotation, rotation_to_quat, yaw_quaternion
from oc_drake.state import RobotState
from oc_drake.statics import center_of_mass_of, mass_model, static_torques


def test_static_torques_balance_gravity_with_the_feet_and_reverse_with_the_load() -> None:
    mm = mass_model()
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    pose = mm.pose(np.zeros(3), np.array([1.0, 0, 0, 0]), q)
    free = static_torques(pose, [])
    # No forces but gravity: the arms' shoulders hold their weight, so their torques are non-zero.
    assert abs(free[g1.JOINT_INDEX["left_shoulder_pitch_joint"]]) > 0.1
    # A hand force that lifts the whole arm's weight at the hand changes the shoulder torque the other way.
    up = static_torques(pose, [(1, pose.tracked_p[1], np.array([0.0, 0.0, 30.0]))])
    assert np.sign(up - free)[g1.JOINT_INDEX["left_elbow_joint"]] != 0
    # Forces on one hand leave the other arm and the legs untouched.
    assert np.allclose(up[g1.JOINT_INDEX["right_elbow_joint"]], free[g1.JOINT_INDEX["right_elbow_joint"]])
    assert np.allclose(up[g1.JOINT_INDEX["left_knee_joint"]], free[g1.JOINT_INDEX["left_knee_joint"]])
    com = center_of_mass_of(pose)
    assert -0.2 < com[2] < 0.2 and abs(com[1]) < 0.02  # near the pelvis, centred sideways


def test_pelvis_wrench_pulls_toward_the_target_and_respects_its_bounds() -> None:
    gains = AssistGains()
    torso = np.array([0.0, 0.0, 1.15])
    target = np.concatenate([[0.0, 0.0, 0.75], yaw_quaternion(0.0), np.zeros(6)])
    level = np.array([0.0, 0.0, 0.75])
    still = pelvis_wrench(target, 0.0, level, yaw_quaternion(0.0), np.zeros(3), np.zeros(3), torso, gains)
    assert np.allclose(still.force, 0.0) and np.allclose(still.torque, 0.0) and np.allclose(still.couple_force, 0.0)
    # Too low and turned: the force lifts, the yaw torque (about the pelvis-to-torso axis) turns back.
    low = pelvis_wrench(target, 0.0, np.array([0.0, 0.0, 0.74]), yaw_quaternion(0.1), np.zeros(3), np.zeros(3), torso, gains)
    assert low.force[2] == pytest.approx(gains.kp_force * 0.01)
    assert low.yaw_torque[2] == pytest.approx(-gains.kp_yaw * 0.1, rel=1e-6)
    assert np.allclose(low.couple_force, 0.0, atol=1e-9)  # no tilt: no couple
    # Pitched forward: the couple pitches it back; the torso is pushed back, the pelvis forward.
    pitched = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), 0.1))
    tilt = pelvis_wrench(target, 0.0, level, pitched, np.zeros(3), np.zeros(3), torso, gains)
    assert tilt.torque[1] == pytest.approx(-gains.kp_tilt * 0.1, rel=1e-6)
    r = torso - level
    assert np.allclose(np.cross(r, tilt.couple_force), tilt.torque - tilt.yaw_torque, atol=1e-9)
    assert tilt.couple_force[0] < 0  # tipped forward (about +y): the torso is pushed back (-x), the pelvis forward
    far = pelvis_wrench(target, 0.0, np.array([1.0, 0.0, 0.0]), yaw_quaternion(2.0), np.ones(3), np.ones(3), torso, gains)
    assert np.linalg.norm(far.force) == pytest.approx(gains.max_force)
    assert np.linalg.norm(far.torque) == pytest.approx(gains.max_torque)
    # The target moves on at its planned velocity between updates.
    moving = target.copy()
    moving[7] = 0.5
    ahead = pelvis_wrench(
        moving, 0.1, np.array([0.05, 0.0, 0.75]), yaw_quaternion(0.0), np.array([0.5, 0, 0]), np.zeros(3), torso, gains
    )
    assert np.allclose(ahead.force, 0.0, atol=1e-9)


def test_gains_reject_negative_or_nan_fields() -> None:
    with pytest.raises(ValueError, match="max_force"):
        AssistGains(max_force=-1.0)
    with pytest.raises(ValueError, match="kd_tilt"):
        AssistGains(kd_tilt=float("nan"))


BOX_HALF = {"box": (0.15, 0.2, 0.3)}
"""The test box's half extents, m."""


def _reference(contacts: tuple[bool, bool, bool, bool], object_xy: tuple[float, float]) -> object:
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    box = np.array([[*object_xy, 0.9, 1.0, 0.0, 0.0, 0.0]])
    start = Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q, box)
    end = Keyframe(np.array([0.1, 0.0, 0.76]), yaw_quaternion(0.0), q, box)
    return build_reference(start, [Phase("p", end, contacts)], object_names=("box",))


def test_the_grip_squeezes_only_an_object_between_the_palms() -> None:
    controller = AssistedController({"box": 2.0}, {"box": 0.8}, AssistGains(grip_safety=2.0), half_extents=BOX_HALF)
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    pose = mass_model().pose(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q)
    between = (pose.tracked_p[1] + pose.tracked_p[2]) / 2
    held = controller(_reference((True, True, True, True), (float(between[0]), float(between[1]))), 1)
    assert held.grasped == "box"
    assert held.squeeze[0] == pytest.approx(2.0 * 2.0 * 9.81 / (2 * combined_friction(0.8, 0.8)))
    aside = controller(_reference((True, True, True, True), (float(between[0]), 2.0)), 1)
    assert aside.grasped is None and np.all(aside.squeeze == 0)
    off = controller(_reference((False, False, True, True), (float(between[0]), float(between[1]))), 1)
    assert off.grasped is None
    # Squeezing changes the arms' feedforward, not the plan's joint positions.
    assert not np.allclose(held.feedforward, off.feedforward)
    assert np.allclose(held.joint_targets - held.feedforward / g1.KP, off.joint_targets - off.feedforward / g1.KP)


def test_two_palms_side_by_side_on_one_face_are_a_push_not_a_grasp() -> None:
    # push-suitcase seed 0: read as a grasp, the push got the grip's squeeze and the arms were flung off the face.
    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF)
    between = _palms_midpoint()
    # The box ahead of the palms, its near face at the palms' line: the centre is between them
    # along the line (the test the grasp had alone), the line itself outside the box.
    ahead = controller(_reference((True, True, True, True), (float(between[0]) + 0.16, float(between[1]))), 1)
    assert ahead.grasped is None and np.all(ahead.squeeze == 0)
    inside = controller(_reference((True, True, True, True), (float(between[0]) + 0.14, float(between[1]))), 1)
    assert inside.grasped == "box"


def _pushed_reference(start_xy: tuple[float, float], end_xy: tuple[float, float]) -> object:
    """Both hands on, the box (BOX_HALF) sliding from ``start_xy`` to ``end_xy`` on the floor while the pelvis follows."""
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    start_box = np.array([[*start_xy, 0.3, 1.0, 0.0, 0.0, 0.0]])
    end_box = np.array([[*end_xy, 0.3, 1.0, 0.0, 0.0, 0.0]])
    shift = np.array([end_xy[0] - start_xy[0], end_xy[1] - start_xy[1], 0.0])
    start = Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q, start_box)
    end = Keyframe(np.array([0.0, 0.0, 0.76]) + shift, yaw_quaternion(0.0), q, end_box)
    return build_reference(start, [Phase("push", end, (True, True, True, True))], object_names=("box",))


def _palms(pelvis_position: np.ndarray, pelvis_quaternion: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(2, 3) the left and right palm points of a configuration, world, m."""
    pose = mass_model().pose(pelvis_position, pelvis_quaternion, joints)
    return g1.palm_points(pose.tracked_p[1:3], pose.tracked_R[1:3])


def _palms_midpoint() -> np.ndarray:
    """The palms' midpoint of the nominal posture standing at the origin."""
    palms = _palms(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), g1.NOMINAL_POSES[g1.DEFAULT_POSE])
    return (palms[0] + palms[1]) / 2


def test_palms_on_a_face_the_plan_moves_push_it_with_what_its_friction_needs() -> None:
    from oc_drake.assist import DEFAULT_SUPPORT_FRICTION

    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF, support_friction=0.5)
    mid = _palms_midpoint()
    # The box's near face (x half extent 0.15) just ahead of the palms, the plan moving it 0.3 m along +x.
    x0 = float(mid[0]) + 0.16
    ref = _pushed_reference((x0, float(mid[1])), (x0 + 0.3, float(mid[1])))
    cmd = controller(ref, 5)
    assert cmd.pushed == "box" and cmd.grasped is None and np.all(cmd.squeeze == 0)
    # What slides it, and what would tip it over its leading bottom edge (the box's bottom at z = 0,
    # 0.15 m of half depth along x) from the palms' height: the force is the smaller, with margins.
    from oc_drake.assist import PUSH_TIP_MARGIN

    slide = AssistGains().push_safety * combined_friction(0.8, 0.5) * 2.0 * 9.81
    tip = PUSH_TIP_MARGIN * 2.0 * 9.81 * 0.15 / float(mid[2])
    assert tip < slide  # palms at the standing robot's hip height push a 0.6 m box high: tipping binds
    need = tip
    assert np.allclose(cmd.push_force, [need, 0.0, 0.0], atol=1e-9)
    slippery = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF, support_friction=0.05)(ref, 5)
    low = AssistGains().push_safety * combined_friction(0.8, 0.05) * 2.0 * 9.81
    assert low < tip and np.allclose(slippery.push_force, [low, 0.0, 0.0], atol=1e-9)  # on ice the friction binds
    # Along the planned motion: a push toward -y gets a force toward -y.
    sideways = controller(_pushed_reference((x0, float(mid[1])), (x0, float(mid[1]) - 0.3)), 5)
    need_y = min(slide, tip * 0.2 / 0.15)  # 0.2 m of half depth along y
    assert sideways.pushed == "box" and sideways.push_force[1] == pytest.approx(-need_y) and abs(sideways.push_force[0]) < 1e-9
    # The push changes the arms' feedforward (the reaction on the palms), not the plan.
    off = AssistedController({"box": 2.0}, {"box": 0.8}, AssistGains(push_safety=0.0), half_extents=BOX_HALF)(ref, 5)
    assert off.pushed is None and np.all(off.push_force == 0)
    assert not np.allclose(cmd.feedforward[ARM_JOINTS], off.feedforward[ARM_JOINTS])
    # A box the plan leaves where it is, or one out of reach, is not pushed.
    still = controller(_pushed_reference((x0, float(mid[1])), (x0, float(mid[1]))), 5)
    assert still.pushed is None
    far = controller(_pushed_reference((x0 + 0.2, float(mid[1])), (x0 + 0.5, float(mid[1]))), 5)
    assert far.pushed is None
    # Without a support friction the floor's default is used, and a negative one is refused.
    assert AssistedController({}, {}).support_friction == DEFAULT_SUPPORT_FRICTION
    with pytest.raises(ValueError, match="support_friction"):
        AssistedController({}, {}, support_friction=-0.1)


def test_a_push_turns_an_object_back_to_its_planned_heading_by_sharing_it_unequally() -> None:
    # push-suitcase seed 4: pushed straight with equal palms, the suitcase turned 0.18 rad and stayed so.
    from oc_drake.assist import PUSH_SPLIT_MAX
    from oc_drake.state import ObjectStates

    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF, support_friction=0.5)
    mid = _palms_midpoint()
    x0 = float(mid[0]) + 0.16
    ref = _pushed_reference((x0, float(mid[1])), (x0 + 0.3, float(mid[1])))
    k = 5
    planned = ref.object_poses[k, 0]

    def measured(yaw: float, rate: float = 0.0) -> ObjectStates:
        pose = planned.copy()
        pose[3:] = yaw_quaternion(yaw)
        return ObjectStates(("box",), pose[None], np.array([[0.0, 0.0, 0.0, 0.0, 0.0, rate]]))

    even = controller(ref, k, measured(0.0))
    assert even.pushed == "box"
    even_ff = even.feedforward.copy()
    # No error: half each, the same feedforward as without the measured objects.
    assert np.allclose(even.feedforward, controller(ref, k).feedforward)
    # Turned counter-clockwise (seen from above) while pushed along +x: the left palm (at +y) pushing
    # harder turns it back clockwise, so the left palm's share rises above half; and the reverse.
    palms = _palms(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])  # type: ignore[attr-defined]
    assert palms[0][1] > palms[1][1]
    ccw = controller.push_split(ref, k, "box", palms, even.push_force, measured(0.01))
    cw = controller.push_split(ref, k, "box", palms, even.push_force, measured(-0.01))
    assert cw < 0.5 < ccw < 0.5 + PUSH_SPLIT_MAX and ccw + cw == pytest.approx(1.0)
    # The torque it asks for: kp x error, from the share moved between the palms.
    d = palms[0] - palms[1]
    lever = d[0] * even.push_force[1] - d[1] * even.push_force[0]
    assert (ccw - 0.5) * lever == pytest.approx(-AssistGains().kp_push_yaw * 0.01)
    # A yaw rate that already turns it back damps the correction; a large error saturates.
    assert ccw > controller.push_split(ref, k, "box", palms, even.push_force, measured(0.01, rate=-0.01))
    assert controller.push_split(ref, k, "box", palms, even.push_force, measured(1.0)) == pytest.approx(0.5 + PUSH_SPLIT_MAX)
    # The split changes the arms' (and the waist's) feedforward, not the legs' or the plan.
    turned = controller(ref, k, measured(0.01))
    legs = np.array([any(j in n for j in ("hip", "knee", "ankle")) for n in g1.JOINT_NAMES])
    assert not np.allclose(turned.feedforward[ARM_JOINTS], even_ff[ARM_JOINTS])
    assert np.allclose(turned.feedforward[legs], even_ff[legs]) and np.all(turned.joint_targets[legs] == even.joint_targets[legs])
    # Gains 0: always half.
    off = AssistedController({"box": 2.0}, {"box": 0.8}, AssistGains(kp_push_yaw=0.0, kd_push_yaw=0.0), half_extents=BOX_HALF)
    assert off.push_split(ref, k, "box", palms, even.push_force, measured(0.3)) == 0.5


def test_the_controller_needs_the_extents_of_every_object_it_may_hold() -> None:
    with pytest.raises(ValueError, match="half_extents.*'box'"):
        AssistedController({"box": 2.0}, {"box": 0.8})
    with pytest.raises(ValueError, match=r"half_extents\['box'\]"):
        AssistedController({"box": 2.0}, {"box": 0.8}, half_extents={"box": (0.1, -0.1, 0.1)})


def test_servo_targets_are_the_plan_plus_feedforward_when_on_the_plan() -> None:
    controller = AssistedController({}, {})
    cmd = controller(_reference((False, False, True, True), (5.0, 5.0)), 0)
    q_plan = cmd.joint_targets - cmd.feedforward / g1.KP
    servo = ServoCommand.from_command(cmd, 0.0)
    on = joint_servo_targets(servo, 0.0, q_plan, AssistGains(stiffness_scale=3.0, arm_stiffness_scale=3.0))
    assert np.allclose(on, cmd.joint_targets)
    behind = joint_servo_targets(servo, 0.0, q_plan - 0.01, AssistGains(stiffness_scale=3.0, arm_stiffness_scale=2.0))
    assert np.allclose((behind - on)[~ARM_JOINTS], 0.03) and np.allclose((behind - on)[ARM_JOINTS], 0.02)


def test_the_hands_hold_a_tilted_box_back_toward_its_planned_tilt() -> None:
    from oc_drake.state import ObjectStates

    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF)
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    pose = mass_model().pose(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q)
    between = (pose.tracked_p[1] + pose.tracked_p[2]) / 2
    ref = _reference((True, True, True, True), (float(between[0]), float(between[1])))
    planned = ref.object_poses[1, 0]
    level = ObjectStates(("box",), planned[None].copy(), np.zeros((1, 6)))
    tilted_q = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), 0.3))  # about the palms' axis (y)
    tilted = ObjectStates(("box",), np.concatenate([planned[:3], tilted_q])[None], np.zeros((1, 6)))
    none = controller(ref, 1)
    same = controller(ref, 1, level)
    held = controller(ref, 1, tilted)
    assert np.allclose(none.feedforward, same.feedforward)  # on plan: no hold torque
    assert not np.allclose(held.feedforward, same.feedforward)
    # The hold torque turns the box back (-y) and is bounded.
    n = np.array([0.0, 1.0, 0.0])
    hold = controller._hold_torque(ref, 1, "box", tilted, n)
    assert hold[1] < 0 and np.linalg.norm(hold) <= controller.gains.max_hold_torque + 1e-12


def _distinct(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` floats, all different (a field written to another's slot cannot go unseen)."""
    return rng.permutation(n) + rng.uniform(0.1, 0.9, n)


def test_the_servo_command_layout_round_trips_every_field() -> None:
    rng = np.random.default_rng(11)
    v = _distinct(rng, ServoCommand.SIZE)
    n = g1.NUM_JOINTS
    command = ServoCommand(v[:n], v[n : 2 * n], v[2 * n : 3 * n], v[3 * n : 4 * n], v[4 * n : 4 * n + 13], float(v[-1]))
    flat = command.to_vector()
    assert ServoCommand.SIZE == 130 and flat.shape == (130,)
    np.testing.assert_array_equal(flat, v)  # the documented order: targets, plan positions, velocities, feedforward, pelvis, time
    back = ServoCommand.from_vector(flat)
    for name in ("joint_targets", "plan_positions", "plan_velocities", "feedforward", "pelvis"):
        np.testing.assert_array_equal(getattr(back, name), getattr(command, name), err_msg=name)
    assert back.time_s == command.time_s and isinstance(back.time_s, float)
    flat[0] = -1.0  # the parsed command owns its floats: later writes to the stored vector do not reach it
    assert back.joint_targets[0] == v[0]
    with pytest.raises(ValueError, match="ServoCommand.*130"):
        ServoCommand.from_vector(np.zeros(129))


def test_the_assist_output_layout_round_trips_every_field() -> None:
    rng = np.random.default_rng(12)
    v = _distinct(rng, AssistOutput.SIZE)
    out = AssistOutput(v[0:3], v[3:6], float(v[6]), float(v[7]), v[8:11], v[11:14])
    flat = out.to_vector()
    assert AssistOutput.SIZE == 14
    np.testing.assert_array_equal(flat, v)  # force, torque, the two impulses, couple force, yaw torque
    back = AssistOutput.from_vector(flat)
    for name in ("force", "torque", "couple_force", "yaw_torque"):
        np.testing.assert_array_equal(getattr(back, name), getattr(out, name), err_msg=name)
    assert (back.force_impulse, back.torque_impulse) == (out.force_impulse, out.torque_impulse)
    # On the pelvis: (yaw torque, force - couple); on the torso: (0, couple).
    np.testing.assert_array_equal(back.body_wrenches(), [[*v[11:14], *(v[0:3] - v[8:11])], [0.0, 0.0, 0.0, *v[8:11]]])
    with pytest.raises(ValueError, match="AssistOutput.*14"):
        AssistOutput.from_vector(np.zeros(15))


def test_the_servo_command_of_a_command_recovers_the_plan_positions() -> None:
    controller = AssistedController({}, {})
    ref = _reference((False, False, True, True), (5.0, 5.0))
    cmd = controller(ref, 3)
    servo = ServoCommand.from_command(cmd, 0.06)
    np.testing.assert_allclose(servo.plan_positions, ref.joint_positions[3], rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(servo.plan_velocities, cmd.joint_velocities)
    np.testing.assert_array_equal(servo.pelvis, cmd.pelvis)
    assert servo.time_s == 0.06


def test_the_assist_core_imports_no_simulator() -> None:
    code = "import sys, oc_drake.assist\nprint(','.join(m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == ""


def test_the_hands_lift_only_the_weight_the_plan_has_off_its_support() -> None:
    """Grasped at rest, lifted 5 cm, put down at rest: no lift, the whole weight from 2 cm up, none again at the place."""
    from oc_drake.assist import LIFT_RAMP_M, carried_fraction

    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    pose = mass_model().pose(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q)
    between = (pose.tracked_p[1] + pose.tracked_p[2]) / 2

    def at(z: float) -> Keyframe:
        return Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q, np.array([[*between[:2], z, 1.0, 0.0, 0.0, 0.0]]))

    start = at(0.9)
    phases = [Phase("grasp", at(0.9), (True, True, True, True)), Phase("lift", at(0.95), (True, True, True, True)),
              Phase("place", at(0.9), (True, True, True, True)), Phase("off", at(0.9), (False, False, True, True))]  # fmt: skip
    ref = build_reference(start, phases, object_names=("box",))
    z = ref.object_poses[:, 0, 2]
    held = np.flatnonzero(ref.contacts[:, 0] & ref.contacts[:, 1])
    fractions = np.array([carried_fraction(ref, int(k), 0) for k in held])
    expected = np.clip((z[held] - 0.9) / LIFT_RAMP_M, 0.0, 1.0)  # rest is 0.9 m at both ends here
    np.testing.assert_allclose(fractions, expected, atol=1e-12)
    assert fractions[0] == 0.0 and fractions[-1] == 0.0 and fractions.max() == 1.0
    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF)
    top = int(held[np.argmax(z[held])])
    rest, lifted = controller(ref, int(held[0])), controller(ref, top)
    assert rest.grasped == lifted.grasped == "box"
    np.testing.assert_array_equal(rest.squeeze, lifted.squeeze)  # the squeeze does not depend on it
    # The lift shows in the shoulders: the arms hold up the box's weight only when lifted.
    shoulder = g1.JOINT_INDEX["left_shoulder_pitch_joint"]
    assert abs(lifted.feedforward[shoulder] - rest.feedforward[shoulder]) > 0.5


def test_an_object_carried_from_one_height_to_another_rests_at_both() -> None:
    from oc_drake.assist import carried_fraction

    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    box = lambda z: np.array([[0.3, 0.0, z, 1.0, 0.0, 0.0, 0.0]])  # noqa: E731
    start = Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q, box(0.2))
    phases = [Phase("up", Keyframe(start.pelvis_position, start.pelvis_quaternion, q, box(0.9)), (True, True, True, True)),
              Phase("down", Keyframe(start.pelvis_position, start.pelvis_quaternion, q, box(0.6)), (True, True, True, True))]  # fmt: skip
    ref = build_reference(start, phases, object_names=("box",))
    assert carried_fraction(ref, 0, 0) == 0.0  # on the floor where it was taken
    assert carried_fraction(ref, ref.num_frames - 1, 0) == 0.0  # on the table where it is let go
    assert carried_fraction(ref, int(np.argmax(ref.object_poses[:, 0, 2])), 0) == 1.0


def test_a_foot_the_plan_lifts_at_an_object_carries_no_weight_even_with_its_flag_on() -> None:
    """A foot flag on with the sole off the floor at an object (a kick's strike, the slide's lifted foot) is no support."""
    from oc_drake.assist import FOOT_SUPPORT_MAX_HEIGHT_M
    from oc_drake.kinematics import ForwardKinematics, standing_base_height
    from oc_drake.planning.legs import solve_leg

    q = np.array(g1.NOMINAL_POSES[g1.DEFAULT_POSE], dtype=float)
    pelvis = np.array([0.0, 0.0, standing_base_height(q)])
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    right_foot = ForwardKinematics((g1.RIGHT_FOOT_BODY,))(pelvis, quat, q)[0][0]
    ball = np.array([[right_foot[0] + 0.3, right_foot[1], 0.11, 1.0, 0.0, 0.0, 0.0]])  # just ahead of the toe

    def reference(lift: float, right_flag: bool, objects: np.ndarray):  # type: ignore[no-untyped-def]
        leg = solve_leg("right", pelvis, quat, right_foot + np.array([0.05, 0.0, lift]), np.eye(3), q)
        kf = Keyframe(pelvis, quat, leg.q, objects)
        names = ("ball",) if len(objects) else ()
        phases = [Phase("strike", kf, (False, False, True, right_flag), duration_s=0.2)]
        return build_reference(kf, phases, object_names=names)

    controller = AssistedController({"ball": 0.45}, {"ball": 0.5}, half_extents={"ball": np.full(3, 0.11)})
    right_leg = [
        g1.JOINT_INDEX[n] for n in g1.JOINT_NAMES if n.startswith("right_") and ("hip" in n or "knee" in n or "ankle" in n)
    ]

    def leg(lift: float, flag: bool, objects: np.ndarray) -> np.ndarray:
        return controller(reference(lift, flag, objects), 3).feedforward[right_leg]

    # 5 cm up at the ball: the flag (a contact with the ball) puts no weight on it.
    assert np.allclose(leg(0.05, True, ball), leg(0.05, False, ball))
    # On the floor the same flag makes the foot a support: the leg then carries a share of the weight.
    assert np.abs(leg(0.0, True, ball) - leg(0.0, False, ball)).max() > 5.0
    # Lifted away from any object (a walk's foot coming down) it keeps its share, as before.
    assert np.abs(leg(0.05, True, np.zeros((0, 7))) - leg(0.05, False, np.zeros((0, 7)))).max() > 5.0
    assert FOOT_SUPPORT_MAX_HEIGHT_M < 0.05


def _robot(pelvis_position: np.ndarray, joints: np.ndarray) -> RobotState:
    """A robot standing still at ``pelvis_position`` (yaw 0) with ``joints``."""
    return RobotState(pelvis_position, yaw_quaternion(0.0), np.zeros(3), np.zeros(3), joints, np.zeros(g1.NUM_JOINTS))


def test_the_palms_are_servoed_onto_the_plan_in_the_face_plane_while_they_close_on_an_object() -> None:
    # In a crouch the arms fell 3 to 9 cm short and low at the grasp (stack-boxes seed 0 #1): the
    # box, held at its centre of mass, turned over in the hands as it was lifted.
    controller = AssistedController({"box": 2.0}, {"box": 0.8}, half_extents=BOX_HALF)
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    pelvis = np.array([0.0, 0.0, 0.76])
    between = _palms_midpoint()
    closing = _reference((False, False, True, True), (float(between[0]), float(between[1])))
    planned = _palms(pelvis, yaw_quaternion(0.0), q)
    # The measured robot 5 cm lower and 3 cm back: a kinematic arm that reaches its targets.
    low = pelvis + np.array([-0.03, 0.0, -0.05])
    offsets = np.zeros(g1.NUM_JOINTS)
    for _ in range(100):  # 2 s of ticks
        offsets = controller.palm_offsets(closing, 1, _robot(low, q + offsets), offsets)
    error = planned - _palms(low, yaw_quaternion(0.0), q + offsets)
    n = (planned[1] - planned[0]) / np.linalg.norm(planned[1] - planned[0])
    in_face = error - (error @ n)[:, None] * n
    assert np.max(np.linalg.norm(in_face, axis=1)) < 0.005  # from 5.8 cm
    assert np.all(offsets[~PALM_JOINTS] == 0.0)  # wrists, waist and legs untouched
    assert np.max(np.abs(offsets)) <= controller.gains.max_palm_offset
    # Held (contacts on), the offsets stay; away from any object they fade; off, they are 0.
    held = _reference((True, True, True, True), (float(between[0]), float(between[1])))
    assert np.array_equal(controller.palm_offsets(held, 1, _robot(low, q), offsets), offsets)
    away = _reference((False, False, True, True), (float(between[0]), 2.0))
    faded = offsets
    for _ in range(50):
        faded = controller.palm_offsets(away, 1, _robot(low, q), faded)
    assert np.max(np.abs(faded)) < 0.01 * np.max(np.abs(offsets))
    off = AssistedController({"box": 2.0}, {"box": 0.8}, AssistGains(palm_rate=0.0), half_extents=BOX_HALF)
    assert np.all(off.palm_offsets(closing, 1, _robot(low, q), offsets) == 0.0)
