"""Keyframes: the IK restart whose palms lie nearest the targets goes first; standing up by the leg IK."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from oc_drake.models import g1
from oc_drake.planning import keyframes
from oc_drake.planning.anchors import HandAnchor
from oc_drake.planning.goals import CfGenConfig
from oc_drake.planning.ik import HandTarget, KeyframeTargets
from oc_drake.planning.keyframes import NOMINAL_HEIGHT, KeyframeBuilder, nearest_first
from oc_drake.planning.legs import LEG_JOINTS, solve_leg
from oc_drake.reference import Keyframe
from oc_drake.spatial import yaw_quaternion, yaw_rotation

Q0 = g1.NOMINAL_POSES[g1.DEFAULT_POSE]


@pytest.fixture(scope="module")
def builder() -> KeyframeBuilder:
    return KeyframeBuilder(CfGenConfig(), warm=False)


def _standing(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, q: np.ndarray = Q0) -> Keyframe:
    return Keyframe(np.array([x, y, NOMINAL_HEIGHT]), yaw_quaternion(yaw), q.copy(), np.zeros((1, 7)))


def _targets(palms: tuple[np.ndarray, np.ndarray], stance_xy: np.ndarray, yaw: float) -> KeyframeTargets:
    return KeyframeTargets(
        stance_xy=stance_xy, yaw=yaw, left_foot=np.zeros(3), right_foot=np.zeros(3), foot_yaw=np.array([yaw, yaw]),
        hands=(HandTarget(palms[0]), HandTarget(palms[1])),
    )  # fmt: skip


def test_nearest_first_moves_only_the_nearest_to_the_front():
    a, b, c, d = (_standing(x=float(k)) for k in range(4))
    assert nearest_first([a, b, c, d], np.array([0.3, 0.5, 0.1, 0.2])) == [c, a, b, d]
    assert nearest_first([a, b, c], np.array([0.2, 0.2, 0.4])) == [a, b, c]  # ties keep the given order
    assert nearest_first([], np.zeros(0)) == []


def test_palm_misses_are_zero_for_the_same_posture_anywhere_and_turned(builder):
    # Targets: the palms of a posture standing at (1, -2) facing 0.7 rad; the same joints at the
    # origin facing 0 miss nothing (the IK starts a candidate at the stance, in the keyframe's heading).
    q = Q0.copy()
    q[g1.JOINT_INDEX["left_shoulder_pitch_joint"]] -= 0.6
    there = _standing(1.0, -2.0, 0.7, q)
    targets = _targets(builder.palms(there), np.array([1.0, -2.0]), 0.7)
    misses = builder.palm_misses([_standing(q=q), _standing(q=Q0)], targets)
    assert misses[0] < 1e-12
    # The nominal arms: the left palm is where the lowered shoulder does not put it.
    left_here = np.array(builder.palms(_standing(q=Q0))[0])
    left_there = yaw_rotation(-0.7) @ (np.array(builder.palms(there)[0]) - np.array([1.0, -2.0, 0.0]))
    assert misses[1] == pytest.approx(np.linalg.norm(left_here - left_there), abs=1e-12)


def test_palm_misses_measure_the_farther_palm(builder):
    kf = _standing(0.3, 0.2, -0.4)
    left, right = builder.palms(kf)
    shift = yaw_rotation(-0.4) @ np.array([0.0, 0.0, 0.05])  # straight up: the same in any heading
    targets = _targets((left + shift, right - 2 * shift), np.array([0.3, 0.2]), -0.4)
    assert builder.palm_misses([kf], targets)[0] == pytest.approx(0.10, abs=1e-12)


def test_a_two_handed_keyframe_starts_from_the_nearest_candidate(builder, monkeypatch):
    # A low grasp: the walk's standing posture is the guess, a crouch is an alternative; the crouch goes first.
    crouch = builder.hands_keyframe(
        _standing(), 0.0,
        HandAnchor(
            np.array([1.0, 0.0]), np.zeros(2), np.array([0.38, 0.17, 0.3]), np.array([0.38, -0.17, 0.3]),
            np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0]), 1,
        ),
        skill="test", phase="crouch", object_pose=np.zeros(7), balanced=True,
    )  # fmt: skip
    tried = _record_guesses(builder, monkeypatch)
    anchor = builder.anchor_at_palms(crouch, 0.0)
    builder.hands_keyframe(_standing(), 0.0, anchor, skill="test", phase="grasp", object_pose=np.zeros(7), alternatives=[crouch])
    assert np.array_equal(tried[0], crouch.joint_positions)


def _record_guesses(builder: KeyframeBuilder, monkeypatch) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """The joint positions of every guess the builder's IK is started from, in order (the list fills as it solves)."""
    tried: list[np.ndarray] = []
    solve = builder.ik.solve

    def recording(targets, guess, **kw):  # type: ignore[no-untyped-def]
        tried.append(guess.joint_positions.copy())
        return solve(targets, guess, **kw)

    monkeypatch.setattr(builder.ik, "solve", recording)
    return tried


def _crouched(builder: KeyframeBuilder) -> Keyframe:
    anchor = HandAnchor(
        np.array([1.0, 0.0]), np.zeros(2), np.array([0.38, 0.17, 0.35]), np.array([0.38, -0.17, 0.35]),
        np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0]), 1,
    )  # fmt: skip
    start = Keyframe(np.array([0.0, 0.0, NOMINAL_HEIGHT]), yaw_quaternion(0.0), Q0.copy(), np.zeros((1, 7)))
    return builder.hands_keyframe(start, 0.0, anchor, skill="test", phase="crouch", object_pose=np.zeros(7), balanced=True)


def _posture_cost(builder: KeyframeBuilder, kf: Keyframe) -> float:
    d = kf.joint_positions - builder.ik.nominal_joints
    return float(d @ d)


def test_standing_up_from_a_crouch_needs_no_snopt_and_matches_the_drake_ik(builder):
    crouch = _crouched(builder)
    feet = np.array(builder.feet(crouch))
    solves = builder.ik.stats.solves
    stand = builder.stand_keyframe(crouch, skill="test", phase="stand")
    assert builder.ik.stats.solves == solves  # the leg IK alone
    assert np.abs(np.array(builder.feet(stand)) - feet).max() < 5e-4
    assert stand.pelvis_position[2] == pytest.approx(NOMINAL_HEIGHT)
    assert np.allclose(stand.pelvis_quaternion, [1.0, 0.0, 0.0, 0.0])
    legs = [g1.JOINT_INDEX[f"{s}_{n}_joint"] for s in ("left", "right") for n in LEG_JOINTS]
    upper = np.setdiff1d(np.arange(g1.NUM_JOINTS), legs)
    assert np.array_equal(stand.joint_positions[upper], Q0[upper])
    # The Drake IK of the same targets (the pelvis free to sink 2 cm and pitch): about the same posture.
    mid = (feet[0, :2] + feet[1, :2]) / 2
    targets = KeyframeTargets(
        stance_xy=mid, yaw=0.0, left_foot=feet[0], right_foot=feet[1], foot_yaw=np.zeros(2),
        pelvis_height=(NOMINAL_HEIGHT - 0.02, NOMINAL_HEIGHT + 0.005), pelvis_pitch=(-0.05, 0.05),
    )  # fmt: skip
    drake = builder.ik.solve(targets, stand, skill="test", phase="stand")
    assert np.abs(stand.joint_positions - drake.joint_positions).max() < 0.05
    assert abs(_posture_cost(builder, stand) - _posture_cost(builder, drake)) < 1e-3


def test_standing_falls_back_to_the_drake_ik_when_a_leg_misses(builder, monkeypatch):
    crouch = _crouched(builder)
    feet = np.array(builder.feet(crouch))

    def missing(*args, **kwargs):
        sol = solve_leg(*args, **kwargs)
        return dataclasses.replace(sol, position_error_m=0.01)

    monkeypatch.setattr(keyframes, "solve_leg", missing)
    solves = builder.ik.stats.solves
    stand = builder.stand_keyframe(crouch, skill="test", phase="stand")
    assert builder.ik.stats.solves == solves + 1
    assert np.abs(np.array(builder.feet(stand)) - feet).max() < 3e-3


def test_palm_misses_follow_a_posture_changed_in_place(builder):
    # The remembered palms are keyed by the posture's values: a joint array written in place is a new posture.
    kf = _standing()
    targets = _targets(builder.palms(kf), np.zeros(2), 0.0)
    assert builder.palm_misses([kf], targets)[0] < 1e-12
    kf.joint_positions[g1.JOINT_INDEX["right_elbow_joint"]] += 0.5
    moved = np.array(builder.palms(_standing(q=kf.joint_positions)))[1] - np.array(targets.hands[1].palm_position)
    assert builder.palm_misses([kf], targets)[0] == pytest.approx(np.linalg.norm(moved), abs=1e-12)


def test_the_nominal_posture_is_the_last_resort_even_when_its_palms_are_nearest(builder, monkeypatch):
    # Targets at the standing posture's own palms, started from a crouch with no restarts (upright):
    # the crouch is tried first; the nominal posture (no hold) only after it fails.
    crouch = _crouched(builder)
    tried = _record_guesses(builder, monkeypatch)
    anchor = builder.anchor_at_palms(_standing(), 0.0)
    builder.hands_keyframe(crouch, 0.0, anchor, skill="test", phase="lift", object_pose=np.zeros(7), upright=True)
    assert np.array_equal(tried[0], crouch.joint_positions)


def test_standing_up_over_feet_far_apart_sinks_the_pelvis(builder):
    # One foot 0.3 m ahead of the pelvis, the other 0.3 m behind (a stumble's long stance): at the
    # nominal height, and 2 cm below it, the legs cannot reach both; the stand-up sinks the pelvis (at
    # most STAND_MAX_SINK_M) rather than failing.
    pelvis = np.array([0.0, 0.0, NOMINAL_HEIGHT - 0.08])
    quat = yaw_quaternion(0.0)
    q = Q0.copy()
    for side, x, y in (("left", 0.3, 0.1), ("right", -0.3, -0.1)):
        sol = solve_leg(side, pelvis, quat, np.array([x, y, -g1.SOLE_Z]), np.eye(3), q)
        assert sol.position_error_m < 1e-4
        q = sol.q
    apart = Keyframe(pelvis, quat, q, np.zeros((1, 7)))
    feet = np.array(builder.feet(apart))
    stand = builder.stand_keyframe(apart, skill="test", phase="stand")
    assert np.abs(np.array(builder.feet(stand)) - feet).max() < 3e-3
    assert NOMINAL_HEIGHT - keyframes.STAND_MAX_SINK_M - 1e-6 <= stand.pelvis_position[2] < NOMINAL_HEIGHT - 0.02


def test_a_solve_stopped_at_the_iteration_limit_goes_on_from_where_it_stopped(monkeypatch):
    # Seen in the carry-box eval (seed 5150, episode 9, a box on a 0.13 m table): the release after the
    # place stopped at SNOPT's 20 iterations with a sole tilted 1.8 degrees, and the first plan failed.
    from oc_drake.errors import PlanningError
    from oc_drake.evaluation.protocol import build, episode
    from oc_drake.planning import ik
    from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
    from oc_drake.planning.task_planner import TaskPlanner

    scene, task = build(episode("carry-box", 5150, 9))
    default = ik.CONTINUATIONS

    def plan(continuations: int):
        monkeypatch.setattr(ik, "CONTINUATIONS", continuations)
        planner = TaskPlanner(scene, task)
        ref = planner.plan_stage(0, robot_state_from_scene(scene), object_states_from_scene(scene))
        return ref, planner.cfgen.ik.stats

    with pytest.raises(PlanningError, match="IterationLimit"):
        plan(0)
    ref, stats = plan(default)
    assert default >= 1 and stats.continuations >= 1
    assert "recover" in ref.phase_names
