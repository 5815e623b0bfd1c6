"""CF-Gen over random scenes: anchors, keyframes, templates, replanning, invariance, refusals."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from oc_drake.errors import PlanningError
from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.models.scene import scene_from_dict
from oc_drake.planning.anchors import SQUEEZE_DEPTH
from oc_drake.planning.cfgen import SKILLS, TEMPLATES, CfGen, Goal, object_states_from_scene, robot_state_from_scene
from oc_drake.planning.output import flow_along
from oc_drake.planning.scenarios import random_scenario
from oc_drake.planning.skills import SLIDE_FOOT_LIFT
from oc_drake.reference import Reference
from oc_drake.spatial import quat_multiply, quat_to_rotation, yaw_quaternion
from oc_drake.state import ObjectStates, RobotState

SCENES = 50
OPTIONAL = {"stand", "waypoint"}
HANDS = ForwardKinematics((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY))
FEET = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))
LOWER, UPPER = g1.joint_limits()


def _plan(skill: str, seed: int) -> tuple[Reference, object, Goal]:
    scene, goal = random_scenario(skill, seed)
    return CfGen(scene).plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal), scene, goal


def _phase_runs(ref: Reference) -> list[tuple[str, np.ndarray]]:
    """(phase name, frame indices) for each run of equal labels."""
    runs: list[tuple[str, list[int]]] = []
    for k, p in enumerate(ref.phase):
        name = ref.phase_names[p]
        if runs and runs[-1][0] == name:
            runs[-1][1].append(k)
        else:
            runs.append((name, [k]))
    return [(n, np.array(ix)) for n, ix in runs]


def _palms(ref: Reference, k: int) -> np.ndarray:
    p, R = HANDS(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])
    return g1.palm_points(p, R)


def _check_common(ref: Reference, skill: str) -> None:
    # Joint limits everywhere; waist roll and yaw locked at zero.
    assert np.all(ref.joint_positions >= LOWER - 1e-9) and np.all(ref.joint_positions <= UPPER + 1e-9)
    for name in ("waist_roll_joint", "waist_yaw_joint"):
        np.testing.assert_allclose(ref.joint_positions[:, g1.JOINT_INDEX[name]], 0.0, atol=1e-9)
    runs = _phase_runs(ref)
    order = [n for n, _ in runs if n not in OPTIONAL]
    template = [n for n, _ in TEMPLATES[skill] if n not in OPTIONAL]
    # A push-suitcase plan is one straight push or two (anchors.push_legs): its template once or twice.
    allowed = [template, template * 2] if skill == "push-suitcase" else [template]
    assert order in allowed, f"{skill}: phases {order} != template {template}"
    flags = dict(TEMPLATES[skill])
    for name, frames in runs:
        if name in OPTIONAL:
            assert not ref.contacts[frames][:, :2].any(), name
            continue
        expected = flags[name]
        end = ref.contacts[frames[-1], :2]
        np.testing.assert_array_equal(end, expected, err_msg=f"{skill}: hand flags at the end of {name}")
        if not any(expected):
            assert not ref.contacts[frames][:, :2].any(), f"{skill}: hands flagged during {name}"
        elif name != "crouch_contact":
            assert ref.contacts[frames][:, :2].all(), f"{skill}: hands not flagged throughout {name}"


def _feet_flat_on_floor(ref: Reference, k: int) -> None:
    p, R = FEET(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])
    for side in range(2):
        sole = p[side] + R[side] @ np.array([0.0, 0.0, g1.SOLE_Z])
        assert abs(sole[2]) < 0.004, f"sole at {sole[2]:.4f} m"
        assert np.degrees(np.arccos(np.clip(R[side][2, 2], -1, 1))) < 1.5


@pytest.mark.parametrize("skill", ["carry-box", "relocate-ball"])
def test_grasp_keyframes_over_random_scenes(skill):
    for seed in range(SCENES):
        ref, scene, goal = _plan(skill, seed)
        _check_common(ref, skill)
        obj = scene.object(goal.object)
        runs = dict(_phase_runs(ref))
        k = runs["crouch_grasp"][-1]  # the grasp keyframe
        palms = _palms(ref, k)
        centre = np.array(obj.pose.position)
        R = obj.pose.rotation
        inset = g1.HAND_SPHERE_RADIUS - SQUEEZE_DEPTH
        if obj.kind == "ball":
            dist = np.linalg.norm(palms - centre, axis=1)
            np.testing.assert_allclose(dist, obj.size[0] + inset, atol=0.01, err_msg=f"seed {seed}")
        else:
            local = (palms - centre) @ R  # palms in the box frame
            half = np.array(obj.half_extents)
            axis = int(np.argmax(np.abs(local[0, :2]) - half[:2]))  # the face the left palm is on
            for side in range(2):
                assert abs(abs(local[side, axis]) - (half[axis] + inset)) < 0.01, f"seed {seed}: palm off its face"
                other = 1 - axis
                assert abs(local[side, other]) <= half[other] + 1e-6 and abs(local[side, 2]) <= half[2] + 1e-6
            assert np.sign(local[0, axis]) != np.sign(local[1, axis])  # opposite faces
        _feet_flat_on_floor(ref, k)
        _feet_flat_on_floor(ref, runs["crouch_place"][-1])
        # The object ends at the goal.
        np.testing.assert_allclose(ref.object_poses[-1, 0, :2], goal.position, atol=1e-6)


@pytest.mark.parametrize("skill", ["push-suitcase", "slide-box", "kick-ball"])
def test_contact_skills_over_random_scenes(skill):
    for seed in range(SCENES):
        ref, scene, goal = _plan(skill, seed)
        _check_common(ref, skill)
        final = ref.object_poses[-1, 0, :2]
        if skill == "push-suitcase":
            for name, frames in _phase_runs(ref):
                if name == "crouch_contact":  # every leg's contact keyframe
                    _feet_flat_on_floor(ref, frames[-1])
            # The suitcase centre is predicted at the goal.
            np.testing.assert_allclose(final, goal.position, atol=0.05, err_msg=f"seed {seed}")  # footstep discretization
        elif skill == "slide-box":
            start = np.array(scene.object(goal.object).pose.position[:2])
            direction = (final - start) / np.linalg.norm(final - start)
            assert np.linalg.norm(final - start) > 0.3
            slide = dict(_phase_runs(ref))["slide"]
            assert np.all(ref.contacts[slide, 3])  # the sliding foot stays in contact
            # While the box moves, the pushing (right) foot is off the floor by the stroke's lift, less the sag of the
            # joints' linear interpolation (up to 5 mm): a sole that sags onto the floor in physics drags, and the
            # stroke barely moves the box (seed 204).
            moving = [
                k
                for k in slide
                if k + 1 < ref.num_frames and np.linalg.norm(ref.object_poses[k + 1, 0, :2] - ref.object_poses[k, 0, :2]) > 1e-5
            ]
            assert moving, f"seed {seed}: the box never moves in the slide"
            for k in moving:
                p, R = FEET(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])
                sole = p[1] + R[1] @ np.array([0.0, 0.0, g1.SOLE_Z])
                assert sole[2] > SLIDE_FOOT_LIFT - 0.01, (
                    f"seed {seed}: the pushing sole {sole[2]:.3f} m above the floor at frame {k}"
                )
            assert float(direction @ (goal.position - start)) > 0
        else:
            np.testing.assert_allclose(final, goal.position, atol=1e-6)
            strike = dict(_phase_runs(ref))["strike"]
            right = ref.contacts[strike, 3]
            assert right.any() and not right.all()  # a brief contact inside the strike


def _moved_scene(scene, goal, yaw, shift):
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s], [s, c]])
    d = scene.to_dict()
    d["robot"]["position"] = [*(Rz @ np.array(d["robot"]["position"]) + shift)]
    d["robot"]["yaw"] = d["robot"]["yaw"] + yaw
    for o in d["objects"]:
        p = np.array(o["pose"]["position"])
        o["pose"]["position"] = [*(Rz @ p[:2] + shift), p[2]]
        o["pose"]["quaternion"] = [*quat_multiply(yaw_quaternion(yaw), np.array(o["pose"]["quaternion"]))]
    return scene_from_dict(d), replace(goal, position=Rz @ goal.position + shift)


@pytest.mark.parametrize("skill", list(SKILLS))
def test_plan_is_invariant_to_moving_the_scene(skill):
    rng = np.random.default_rng(7)
    for seed in (1, 2):
        scene, goal = random_scenario(skill, seed)
        ref = CfGen(scene).plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)
        moved, moved_goal = _moved_scene(scene, goal, float(rng.uniform(-np.pi, np.pi)), rng.uniform(-5, 5, 2))
        ref2 = CfGen(moved).plan(robot_state_from_scene(moved), object_states_from_scene(moved), moved_goal)
        assert ref.num_frames == ref2.num_frames
        np.testing.assert_allclose(flow_along(ref), flow_along(ref2), atol=1e-6, rtol=0)


@pytest.mark.parametrize("skill", ["carry-box", "relocate-ball", "push-suitcase"])
def test_replan_from_a_perturbed_object_starts_at_the_robot_and_reaches_the_object(skill):
    for seed in (0, 4, 9):
        scene, goal = random_scenario(skill, seed)
        planner = CfGen(scene)
        objects = object_states_from_scene(scene)
        ref = planner.plan(robot_state_from_scene(scene), objects, goal)
        k = int(dict(_phase_runs(ref))["approach"][len(dict(_phase_runs(ref))["approach"]) // 2])
        robot = RobotState.standing(ref.joint_positions[k], ref.pelvis_position[k], ref.pelvis_quaternion[k])
        poses = objects.poses.copy()
        poses[0, :2] += [0.10, -0.08]
        poses[0, 3:] = quat_multiply(yaw_quaternion(0.5), poses[0, 3:])
        moved = ObjectStates(objects.names, poses, objects.velocities)
        new = planner.replan(robot, moved, goal)
        np.testing.assert_allclose(new.pelvis_position[0], robot.base_position, atol=1e-9)
        np.testing.assert_allclose(new.joint_positions[0], robot.joint_positions, atol=1e-9)
        np.testing.assert_allclose(new.object_poses[0, 0, :3], poses[0, :3], atol=1e-9)
        np.testing.assert_allclose(quat_to_rotation(new.object_poses[0, 0, 3:]), quat_to_rotation(poses[0, 3:]), atol=1e-9)
        contact = "crouch_grasp" if skill != "push-suitcase" else "crouch_contact"
        kc = next(ix for n, ix in _phase_runs(new) if n == contact)[-1]  # the first contact (a push may have two legs)
        palms = _palms(new, kc)
        half = np.array(scene.object(goal.object).half_extents)
        local = (palms - poses[0, :3]) @ quat_to_rotation(poses[0, 3:])
        # The palms touch the moved object (inside its bounding box grown by a hand sphere).
        assert np.all(np.abs(local) <= half + g1.HAND_SPHERE_RADIUS + 0.01), f"seed {seed}"


def test_replan_while_carrying_carries_on():
    scene, goal = random_scenario("carry-box", 2)
    planner = CfGen(scene)
    ref = planner.plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)
    transport = dict(_phase_runs(ref))["transport"]
    k = int(transport[len(transport) // 2])
    robot = RobotState.standing(ref.joint_positions[k], ref.pelvis_position[k], ref.pelvis_quaternion[k])
    objects = ObjectStates(("box",), ref.object_poses[k].copy(), np.zeros((1, 6)))
    new = planner.replan(robot, objects, goal)
    names = [n for n, _ in _phase_runs(new)]
    assert names[0] == "transport" and "crouch_grasp" not in names
    np.testing.assert_allclose(new.object_poses[-1, 0, :2], goal.position, atol=1e-6)


def _box_scene(size, z, extra=()):
    return scene_from_dict(
        {
            "objects": [
                {"name": "box", "kind": "box", "size": size, "mass": 1.0, "pose": {"position": [1.0, 0.0, z]}},
                *extra,
            ]
        }
    )


def _plan_scene(scene, goal):
    return CfGen(scene).plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)


def test_a_box_tipped_onto_its_side_is_grasped_across_the_faces_it_rests_between():
    # Seen in physics (carry-box eval seed 917, episode 7): a box put down tipped over onto its side; every
    # replan took its frame's y, now vertical, for a horizontal axis and put one palm above the other.
    scene = _box_scene([0.39, 0.2, 0.34], 0.17)
    goal = Goal("carry-box", "box", np.array([-0.5, 1.2]))
    objects = object_states_from_scene(scene)
    poses = objects.poses.copy()
    tipped = quat_multiply(yaw_quaternion(0.4), np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]))
    poses[0] = [1.0, 0.0, 0.1, *tipped]  # on a 0.39 x 0.34 face, 0.2 high
    ref = CfGen(scene).replan(robot_state_from_scene(scene), ObjectStates(objects.names, poses, objects.velocities), goal)
    kc = dict(_phase_runs(ref))["crouch_grasp"][-1]
    palms = _palms(ref, kc)
    assert abs(palms[0, 2] - palms[1, 2]) < 0.02  # side by side, not one above the other
    local = (palms - poses[0, :3]) @ quat_to_rotation(poses[0, 3:])
    half = np.array(scene.object("box").half_extents)
    assert np.all(np.abs(local) <= half + g1.HAND_SPHERE_RADIUS + 0.01)
    np.testing.assert_allclose(ref.object_poses[-1, 0, :2], goal.position, atol=1e-6)
    assert ref.object_poses[-1, 0, 2] == pytest.approx(0.1, abs=1e-6)  # put down on the same face


def test_unreachable_goals_raise_planning_error():
    high = _box_scene(
        [0.3, 0.3, 0.3],
        3.0,
        [{"name": "tower", "kind": "table", "size": [0.5, 0.5, 2.85], "pose": {"position": [1.0, 0.0, 1.425]}}],
    )
    with pytest.raises(PlanningError, match="carry-box"):
        _plan_scene(high, Goal("carry-box", "box", np.array([0.0, 1.5])))
    tiny = _box_scene([0.01, 0.01, 0.01], 0.005)
    with pytest.raises(PlanningError, match="no graspable face pair"):
        _plan_scene(tiny, Goal("carry-box", "box", np.array([0.0, 1.5])))
    walled = _box_scene(
        [0.3, 0.3, 0.3], 0.15, [{"name": "wall", "kind": "wall", "size": [0.2, 3.0, 1.0], "pose": {"position": [2.0, 1.0, 0.5]}}]
    )
    with pytest.raises(PlanningError, match="inside wall 'wall'"):
        _plan_scene(walled, Goal("carry-box", "box", np.array([2.0, 1.0])))
    with pytest.raises(PlanningError, match="unknown skill"):
        _plan_scene(walled, Goal("juggle", "box", np.array([2.0, 1.0])))
    with pytest.raises(PlanningError, match="is a box"):
        _plan_scene(walled, Goal("kick-ball", "box", np.array([2.0, 1.0])))


def test_torso_adaptation_off_cannot_reach_a_floor_box():
    from oc_drake.planning.cfgen import CfGenConfig

    scene = _box_scene([0.3, 0.3, 0.25], 0.125)
    goal = Goal("carry-box", "box", np.array([0.0, 1.5]))
    assert _plan_scene(scene, goal).num_frames > 0
    planner = CfGen(scene, CfGenConfig(torso_adaptation=False))
    with pytest.raises(PlanningError, match="crouch_grasp"):
        planner.plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)


def test_carry_a_box_from_the_floor_onto_a_table():
    table = {"name": "table", "kind": "table", "size": [0.6, 0.6, 0.5], "pose": {"position": [0.6, 1.6, 0.25]}}
    scene = _box_scene([0.3, 0.3, 0.3], 0.15, [table])
    goal = Goal("carry-box", "box", np.array([0.6, 1.6]), support="table")
    ref = _plan_scene(scene, goal)
    _check_common(ref, "carry-box")
    placed = ref.object_poses[-1, 0]
    np.testing.assert_allclose(placed[:2], [0.6, 1.6], atol=1e-6)
    assert placed[2] == pytest.approx(0.5 + 0.15)  # resting on the table top
    # Without the support the same target lies inside the table: refused.
    with pytest.raises(PlanningError, match="inside table 'table'"):
        _plan_scene(scene, Goal("carry-box", "box", np.array([0.6, 1.6])))


def test_the_robot_stands_clear_of_the_table_it_picks_from():
    """Feet outside the table's footprint at the grasp (a kinematic plan that stands in the table is wrong)."""
    checked = 0
    for seed in range(SCENES):
        scene, goal = random_scenario("carry-box", seed)
        tables = [o for o in scene.objects if o.kind == "table"]
        if not tables:
            continue
        ref = CfGen(scene).plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)
        k = dict(_phase_runs(ref))["crouch_grasp"][-1]
        p, R = FEET(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])
        table = tables[0]
        for side in range(2):
            toe = p[side] + R[side] @ np.array([0.12, 0.0, g1.SOLE_Z])
            local = table.pose.rotation.T @ (toe - np.array(table.pose.position))
            assert np.any(np.abs(local[:2]) > np.array(table.half_extents[:2])), f"seed {seed}: a toe inside the table"
        checked += 1
    assert checked >= 10


def test_the_waypoint_goes_round_an_object_on_the_straight_path_only():
    from oc_drake.planning.anchors import ObjectGeometry
    from oc_drake.planning.skills import SkillPhases

    def box_at(x: float, y: float) -> ObjectGeometry:
        return ObjectGeometry("box", np.array([x, y, 0.15]), np.eye(3), np.array([0.15, 0.15, 0.15]))

    start, goal = np.zeros(2), np.array([2.0, 0.0])
    clearance = math.hypot(0.15, 0.15) + 0.30
    # Just left of the path: pass it on the right, the clearance from its centre.
    np.testing.assert_allclose(SkillPhases.waypoint(start, goal, box_at(1.0, 0.1)), [1.0, 0.1 - clearance])
    np.testing.assert_allclose(SkillPhases.waypoint(start, goal, box_at(1.0, -0.1)), [1.0, -0.1 + clearance])
    assert SkillPhases.waypoint(start, goal, box_at(1.0, 0.6)) is None  # clear of the path
    assert SkillPhases.waypoint(start, goal, box_at(-0.5, 0.0)) is None  # behind the start
    assert SkillPhases.waypoint(start, goal, box_at(2.5, 0.0)) is None  # beyond the goal


def test_a_box_hung_tilted_at_its_place_is_put_down_again_to_land_on_the_target():
    """A grip 3 cm behind the centre hangs the box 25 degrees tilted on its far edge: moved so its landing is the target."""
    from oc_drake.planning.anchors import HandAnchor, ObjectGeometry
    from oc_drake.planning.keyframes import NOMINAL_HEIGHT
    from oc_drake.planning.landing import box_corners, landing_pose
    from oc_drake.planning.skills import PLACE_AGAIN_CLEARANCE
    from oc_drake.reference import Keyframe
    from oc_drake.spatial import axis_angle_to_rotation, rotation_to_quat

    half = np.array([0.15, 0.17, 0.15])
    scene = _box_scene([0.3, 0.34, 0.3], 0.15)
    planner = CfGen(scene)
    R = axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), math.radians(25.0))
    centre = np.array([0.98, 0.0, 0.0])
    centre[2] = -box_corners(np.array([*centre, *rotation_to_quat(R)]), half)[:, 2].min()  # lowest corner on the floor
    pose = np.array([*centre, *rotation_to_quat(R)])
    # The palms on the side faces, 7 cm below the top and 3 cm behind the centre, pressed as a grasp presses them.
    inset = g1.HAND_SPHERE_RADIUS - SQUEEZE_DEPTH
    left, right = (centre + R @ np.array([-0.03, s * (half[1] + inset), half[2] - 0.07]) for s in (1.0, -1.0))
    anchor = HandAnchor(np.array([1.0, 0.0]), np.array([0.5, 0.0]), left, right, np.array([0.0, -1.0, 0.0]),
                        np.array([0.0, 1.0, 0.0]), 1)  # fmt: skip
    standing = Keyframe(
        np.array([0.5, 0.0, NOMINAL_HEIGHT]), yaw_quaternion(0.0), g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(), pose[None]
    )
    held = planner.keyframes.hands_keyframe(
        standing, 0.0, anchor, skill="carry-box", phase="crouch_place", object_pose=pose, balanced=True
    )
    robot = RobotState.standing(held.joint_positions, held.pelvis_position, held.pelvis_quaternion)
    objects = ObjectStates(("box",), pose[None], np.zeros((1, 6)))
    target = np.array([1.0, 0.0])
    goal = Goal("carry-box", "box", target, support_top=0.0)
    obj = ObjectGeometry.from_pose("box", pose, half)
    assert planner.skills.gripping(robot, obj) and planner.skills.placing(robot, obj, goal)
    landed = landing_pose(pose, half, 0.0)
    assert landed[0] < target[0] - 0.08  # let go now, it would tip over its far edge toward the robot
    ref = planner.replan(robot, objects, Goal("carry-box", "box", target))
    runs = dict(_phase_runs(ref))
    assert [n for n, _ in _phase_runs(ref)] == ["lift", "transport", "crouch_place", "recover"]
    start, place = 0, int(runs["crouch_place"][-1])
    moved = _palms(ref, place).mean(axis=0) - _palms(ref, start).mean(axis=0)
    shift = target - landed[:2]
    measured = float(moved[:2] @ shift / (shift @ shift))  # the whole move, or half of it when out of reach
    assert measured == pytest.approx(1.0, abs=0.05) or measured == pytest.approx(0.5, abs=0.05)
    fraction = 1.0 if measured > 0.75 else 0.5
    tol = 2 * 0.004 + 0.001
    np.testing.assert_allclose(moved[:2], fraction * shift, atol=tol)
    assert abs(moved[2]) < tol  # down again to where the corner touches the floor
    heights = [_palms(ref, k).mean(axis=0)[2] for k in range(place + 1)]
    # Raised the clearance, never more: each keyframe within its 4 mm box, a few mm of arc between
    # them (one keyframe over the whole move arcs the palms by 2 cm).
    assert max(heights) <= heights[0] + PLACE_AGAIN_CLEARANCE + 0.008
    np.testing.assert_allclose(ref.object_poses[-1, 0, :2], landed[:2] + fraction * shift, atol=1e-9)
    feet = np.array([FEET(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])[0] for k in range(place + 1)])
    assert np.abs(feet - feet[0]).max() < 0.006  # joint-space interpolation: a few mm between keyframes


def _pelvis_outside(ref: Reference, k: int, footprint) -> float:
    """How far the pelvis at frame ``k`` lies outside ``footprint`` (negative: inside), m."""
    local = footprint.R.T @ (ref.pelvis_position[k, :2] - footprint.centre)
    return float(np.max(np.abs(local) - footprint.half))


@pytest.mark.parametrize("robot_yaw", [0.0, 1.2, -2.6])
def test_a_box_on_a_table_is_grasped_from_outside_the_tables_footprint_whatever_the_robots_heading(robot_yaw):
    # The skills plan in the robot's frame: the table must be moved into it too (before, the table was
    # looked up at its world pose with the box's local one, and only a robot at the origin facing +x
    # stood clear of it).
    from oc_drake.planning.routes import Footprint
    from oc_drake.planning.supports import SUPPORT_CLEARANCE

    c, s = np.cos(0.5), np.sin(0.5)
    table_xy = np.array([1.8, 0.4])
    box_xy = table_xy - 0.08 * np.array([c, s])  # 0.12 m in from the table's edge toward the robot
    q = [float(v) for v in yaw_quaternion(0.5)]
    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": robot_yaw},
            "objects": [
                {
                    "name": "table",
                    "kind": "table",
                    "size": [0.7, 0.7, 0.6],
                    "pose": {"position": [*table_xy, 0.3], "quaternion": q},
                },
                {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [*box_xy, 0.75], "quaternion": q}},
            ],
        }
    )
    ref = _plan_scene(scene, Goal("carry-box", "box", np.array([-1.0, 1.0])))
    footprint = Footprint(table_xy, 0.5, np.array([0.35, 0.35]))
    grasp = dict(_phase_runs(ref))["crouch_grasp"][-1]
    assert _pelvis_outside(ref, grasp, footprint) >= SUPPORT_CLEARANCE - 1e-6
    # And no frame of the plan has the pelvis over the table.
    assert min(_pelvis_outside(ref, k, footprint) for k in range(ref.num_frames)) > 0.0


def test_a_walk_to_a_box_behind_a_table_goes_round_the_table():
    # Seen in the carry-box eval (seed 5150, episode 0): a box knocked off its table lay behind it; the
    # straight walk ran into the table and the robot pushed against it for 800 s.
    from oc_drake.planning.routes import Footprint

    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": 0.3},
            "objects": [
                {"name": "table", "kind": "table", "size": [0.7, 0.7, 0.6], "pose": {"position": [1.5, 0.0, 0.3]}},
                {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [2.6, 0.1, 0.15]}},
            ],
        }
    )
    ref = _plan_scene(scene, Goal("carry-box", "box", np.array([3.5, 1.5])))
    footprint = Footprint(np.array([1.5, 0.0]), 0.0, np.array([0.35, 0.35]))
    assert min(_pelvis_outside(ref, k, footprint) for k in range(ref.num_frames)) > 0.1


@pytest.mark.parametrize(("table_height", "robot_yaw"), [(0.67, 0.0), (0.62, 2.0), (0.45, 0.0)])
def test_no_hand_passes_under_the_top_of_the_table_a_box_is_grasped_from(table_height, robot_yaw):
    # Seen in the carry-box eval (seed 9393, episode 4, a 0.67 m table): at the stance the hands hung
    # under the table's top, rose into its edge on the way to the pre-grasp and stayed 19 cm low; the
    # lift then flipped the box onto the table, out of reach. Where the hands hang lower than the top
    # the robot now stands further back and raises them first.
    from oc_drake.planning.routes import Footprint

    table_xy = np.array([1.6, 0.3])
    box_size = [0.3, 0.25, 0.22]
    box_xy = table_xy - np.array([0.35 - box_size[0] / 2 - 0.02, 0.0])  # near the edge that faces the robot
    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": robot_yaw},
            "objects": [
                {
                    "name": "table",
                    "kind": "table",
                    "size": [0.7, 0.7, table_height],
                    "pose": {"position": [*table_xy, table_height / 2]},
                },
                {"name": "box", "kind": "box", "size": box_size, "pose": {"position": [*box_xy, table_height + box_size[2] / 2]}},
            ],
        }
    )
    ref = _plan_scene(scene, Goal("carry-box", "box", np.array([-1.0, 1.0])))
    footprint = Footprint(table_xy, 0.0, np.array([0.35, 0.35]))
    lift = dict(_phase_runs(ref))["lift"][0]
    for k in range(lift):
        for palm in _palms(ref, k):
            if footprint.contains(palm[:2], g1.HAND_SPHERE_RADIUS):
                assert palm[2] - g1.HAND_SPHERE_RADIUS >= table_height - 1e-3, (k, palm)


@pytest.mark.parametrize("box_yaw", [0.0, 0.6])
def test_a_box_fallen_beside_a_table_is_grasped_from_the_side_away_from_the_table(box_yaw):
    # Seen in the carry-box eval (seed 5150, episode 7): the box fell off its table and lay beside it,
    # the robot on the table's side. The face nearest the robot put the grasp stance inside the
    # table's footprint; the robot walked into the table and the monitor replanned every 28 s for 800 s.
    from oc_drake.planning.routes import Footprint
    from oc_drake.planning.skills import STANCE_PROP_MARGIN_M

    q = [float(v) for v in yaw_quaternion(box_yaw)]
    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": 0.0},
            "objects": [
                {"name": "table", "kind": "table", "size": [0.7, 0.7, 0.5], "pose": {"position": [1.0, 0.0, 0.25]}},
                {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [1.6, 0.0, 0.15], "quaternion": q}},
            ],
        }
    )
    ref = _plan_scene(scene, Goal("carry-box", "box", np.array([0.0, -2.0])))
    footprint = Footprint(np.array([1.0, 0.0]), 0.0, np.array([0.35, 0.35]))
    grasp = dict(_phase_runs(ref))["crouch_grasp"][0]
    assert _pelvis_outside(ref, grasp, footprint) >= STANCE_PROP_MARGIN_M
    assert min(_pelvis_outside(ref, k, footprint) for k in range(ref.num_frames)) > 0.1


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_box_beside_another_is_grasped_with_the_palms_clear_of_it(side):
    # Seen on stack-boxes eval seed 1 #0: a box knocked off the stack lay beside the one to be grasped, the
    # left palm's pre-grasp inside it; the hand struck it at every try until the stall give-up.
    from oc_drake.planning.anchors import PRE_GRASP_CLEARANCE
    from oc_drake.planning.routes import Footprint

    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0], "yaw": 0.0},
            "objects": [
                {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.25], "pose": {"position": [1.2, 0.0, 0.125]}},
                {"name": "other", "kind": "box", "size": [0.3, 0.3, 0.25], "pose": {"position": [1.2, side * 0.36, 0.125]}},
            ],
        }
    )
    ref = _plan_scene(scene, Goal("carry-box", "box", np.array([-1.0, 0.0])))
    other = Footprint(np.array([1.2, side * 0.36]), 0.0, np.array([0.15, 0.15]))
    grasp = dict(_phase_runs(ref))["crouch_grasp"]
    # Approached from the robot's side the palms would close on the faces toward and away from the other box.
    for k in range(grasp[0], grasp[-1] + 1):
        for palm in _palms(ref, k):
            assert not other.contains(palm[:2], g1.HAND_SPHERE_RADIUS), (k, palm)
    closed = _palms(ref, grasp[-1])
    assert abs(closed[0, 0] - closed[1, 0]) > 0.3 - 2 * PRE_GRASP_CLEARANCE  # across x: approached along y


@pytest.mark.parametrize("seed", [0, 3])
def test_a_kick_swings_through_the_ball_at_speed_and_the_plan_rolls_the_ball_to_the_goal(seed):
    from oc_drake.planning.skills import KICK_DECELERATION, KICK_SPEED_GAIN, kick_speed

    ref, scene, goal = _plan("kick-ball", seed)
    runs = _phase_runs(ref)
    names = [n for n, _ in runs]
    strike = [frames for n, frames in runs if n == "strike"][0]
    ball = scene.object(goal.object)
    start = np.array(ball.pose.position[:2])
    distance = float(np.linalg.norm(np.asarray(goal.position[:2]) - start))
    # The ball stays put until the swing is done, then rolls out along the line to the goal and stops on it.
    rolling = int(np.flatnonzero(np.linalg.norm(ref.object_poses[:, 0, :2] - start, axis=1) > 1e-9)[0])
    assert rolling > strike[-1] and names[-1] == "recover"
    np.testing.assert_allclose(ref.object_poses[-1, 0, :2], goal.position[:2], atol=1e-9)
    speeds = np.linalg.norm(np.diff(ref.object_poses[rolling - 1 :, 0, :2], axis=0), axis=1) / ref.dt
    assert speeds[0] == pytest.approx(kick_speed(distance), rel=0.05)
    assert np.all(np.diff(speeds[speeds > 1e-9]) <= 1e-9)  # decelerating
    assert kick_speed(distance) ** 2 / (2 * KICK_DECELERATION) == pytest.approx(distance)
    # The right toe sweeps through the ball's back, at about the speed the kick needs.
    p, _ = FEET(ref.pelvis_position[strike], ref.pelvis_quaternion[strike], ref.joint_positions[strike])
    toe = p[:, 1, :2] + 0.12 * (np.asarray(goal.position[:2]) - start) / distance
    along = (toe - start) @ ((np.asarray(goal.position[:2]) - start) / distance)
    r = float(ball.size[0])
    assert along.min() < -r < along.max()
    foot_speed = np.abs(np.diff(along)) / ref.dt
    assert foot_speed.max() > 0.8 * kick_speed(distance) / KICK_SPEED_GAIN
