"""Leg IK: reaches what FK made, moves only its leg, respects limits, and its Jacobian is the chain's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from oc_drake.kinematics import ForwardKinematics, standing_base_height
from oc_drake.models import g1
from oc_drake.planning import legs
from oc_drake.planning.legs import foot_pose, solve_leg
from oc_drake.spatial import quat_multiply, quat_to_rotation, rotation_log, yaw_quaternion

Q0 = g1.NOMINAL_POSES["knees_bent"]
LOWER, UPPER = g1.joint_limits()
SIDES = ("left", "right")


def _leg_indices(side: str) -> np.ndarray:
    return np.array([g1.JOINT_INDEX[f"{side}_{name}_joint"] for name in legs.LEG_JOINTS])


def _random_pelvis(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    position = np.array([*rng.uniform(-1, 1, 2), standing_base_height(Q0) + rng.uniform(-0.05, 0.02)])
    tilt = np.array([1.0, *rng.uniform(-0.05, 0.05, 3)])
    quaternion = quat_multiply(yaw_quaternion(rng.uniform(-np.pi, np.pi)), tilt / np.linalg.norm(tilt))
    return position, quaternion


def _angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.linalg.norm(rotation_log(R_a.T @ R_b)))


@pytest.mark.parametrize("side", SIDES)
def test_reaches_random_reachable_targets(side):
    rng = np.random.default_rng(0 if side == "left" else 1)
    idx = _leg_indices(side)
    for _ in range(100):
        pelvis_p, pelvis_q = _random_pelvis(rng)
        q_true = Q0.copy()
        q_true[idx] = np.clip(Q0[idx] + rng.uniform(-0.35, 0.35, 6), LOWER[idx], UPPER[idx])
        p_target, R_target = foot_pose(side, pelvis_p, pelvis_q, q_true)
        sol = solve_leg(side, pelvis_p, pelvis_q, p_target, R_target, Q0)
        p, R = foot_pose(side, pelvis_p, pelvis_q, sol.q)  # checked independently of the solver's own figures
        assert np.linalg.norm(p - p_target) < 1e-5
        assert _angle(R, R_target) < 1e-4
        assert sol.position_error_m == pytest.approx(np.linalg.norm(p - p_target), abs=1e-9)
        assert sol.rotation_error_rad == pytest.approx(_angle(R, R_target), abs=1e-7)
        assert sol.iterations <= 10


@pytest.mark.parametrize("side", SIDES)
def test_only_that_leg_moves(side):
    rng = np.random.default_rng(2)
    q_guess = np.clip(Q0 + rng.uniform(-0.3, 0.3, g1.NUM_JOINTS), LOWER, UPPER)
    pelvis_p, pelvis_q = _random_pelvis(rng)
    p_target, R_target = foot_pose(side, pelvis_p, pelvis_q, q_guess)
    p_target = p_target + np.array([0.05, -0.02, 0.04])
    sol = solve_leg(side, pelvis_p, pelvis_q, p_target, R_target, q_guess)
    assert sol.position_error_m < 1e-5
    others = np.setdiff1d(np.arange(g1.NUM_JOINTS), _leg_indices(side))
    np.testing.assert_array_equal(sol.q[others], q_guess[others])
    assert not np.allclose(sol.q[_leg_indices(side)], q_guess[_leg_indices(side)])
    assert sol.q is not q_guess


@pytest.mark.parametrize("side", SIDES)
def test_unreachable_target_reports_a_large_error_within_limits(side):
    pelvis_p = np.array([0.0, 0.0, standing_base_height(Q0)])
    pelvis_q = np.array([1.0, 0.0, 0.0, 0.0])
    hip = ForwardKinematics((f"{side}_hip_pitch_link",))(pelvis_p, pelvis_q, Q0)[0][0]
    sol = solve_leg(side, pelvis_p, pelvis_q, hip - np.array([0.0, 0.0, 1.0]), np.eye(3), Q0)
    assert sol.position_error_m > 0.2  # the leg is about 0.7 m long
    assert np.all(sol.q >= LOWER) and np.all(sol.q <= UPPER)
    p, _ = foot_pose(side, pelvis_p, pelvis_q, sol.q)
    assert sol.position_error_m == pytest.approx(np.linalg.norm(p - (hip - [0, 0, 1.0])), abs=1e-9)
    assert p[2] < hip[2] - 0.6  # still the best it could do: the leg reaches down


def test_a_guess_outside_the_limits_is_clipped():
    q_guess = Q0.copy()
    idx = _leg_indices("left")
    q_guess[idx] = UPPER[idx] + 0.5
    pelvis_p, pelvis_q = np.array([0.0, 0.0, 0.757]), np.array([1.0, 0.0, 0.0, 0.0])
    p_target, R_target = foot_pose("left", pelvis_p, pelvis_q, Q0)
    sol = solve_leg("left", pelvis_p, pelvis_q, p_target, R_target, q_guess)
    assert np.all(sol.q >= LOWER) and np.all(sol.q <= UPPER)


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("generic_axes", [False, True])
def test_analytic_jacobian_matches_finite_differences(side, generic_axes):
    chain = legs._chain(side)
    if generic_axes:  # the Rodrigues path, for axes that are not coordinate axes (the G1 has none)
        chain = dataclasses.replace(chain, joints=tuple(dataclasses.replace(j, axis_index=-1) for j in chain.joints))
    rng = np.random.default_rng(3)
    pelvis_p, pelvis_q = _random_pelvis(rng)
    q = np.clip(Q0 + rng.uniform(-0.4, 0.4, g1.NUM_JOINTS), LOWER, UPPER)
    idx = chain.joint_index
    R_base = legs._columns(quat_to_rotation(pelvis_q))
    p, cols, rows = legs._leg_fk(chain, R_base, tuple(pelvis_p), q[idx].tolist())
    p_ref, R_ref = foot_pose(side, pelvis_p, pelvis_q, q)
    np.testing.assert_allclose(p, p_ref, atol=1e-12)
    np.testing.assert_allclose(np.array(cols).T, R_ref, atol=1e-12)
    J = np.array(rows)
    eps = 1e-6
    J_fd = np.zeros((6, 6))
    for i in range(6):
        dq = q.copy()
        dq[idx[i]] += eps
        p2, R2 = foot_pose(side, pelvis_p, pelvis_q, dq)
        J_fd[:3, i] = (p2 - p_ref) / eps
        J_fd[3:, i] = rotation_log(R2 @ R_ref.T) / eps
    np.testing.assert_allclose(J, J_fd, atol=2e-6)


def test_bad_side_and_shapes_raise_value_errors():
    p, R = foot_pose("left", np.zeros(3), np.array([1.0, 0, 0, 0]), Q0)
    with pytest.raises(ValueError, match="side"):
        solve_leg("middle", np.zeros(3), np.array([1.0, 0, 0, 0]), p, R, Q0)
    with pytest.raises(ValueError, match="q_guess"):
        solve_leg("left", np.zeros(3), np.array([1.0, 0, 0, 0]), p, R, Q0[:12])
    with pytest.raises(ValueError, match="side"):
        foot_pose("up", np.zeros(3), np.array([1.0, 0, 0, 0]), Q0)


def test_foot_pose_remembers_configurations_by_value_not_by_array():
    # The cache is keyed by the inputs' bits: an array changed in place is a new configuration,
    # and a caller writing into a returned pose does not reach the cached one.
    fk = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))
    pelvis_p, pelvis_q = _random_pelvis(np.random.default_rng(7))
    q = Q0.copy()
    first, _ = foot_pose("left", pelvis_p, pelvis_q, q)
    first[:] = 99.0
    q[g1.JOINT_INDEX["left_knee_joint"]] += 0.3
    p, R = foot_pose("left", pelvis_p, pelvis_q, q)
    p_fresh, R_fresh = fk(pelvis_p, pelvis_q, q)
    assert np.array_equal(p, p_fresh[0]) and np.array_equal(R, R_fresh[0])
    q[g1.JOINT_INDEX["left_knee_joint"]] -= 0.3
    again, _ = foot_pose("left", pelvis_p, pelvis_q, q)
    assert np.array_equal(again, fk(pelvis_p, pelvis_q, Q0)[0][0])
    right, _ = foot_pose("right", pelvis_p, pelvis_q, q)
    assert np.array_equal(right, fk(pelvis_p, pelvis_q, Q0)[0][1])


def test_foot_pose_cache_stays_bounded():
    pelvis_p, pelvis_q = _random_pelvis(np.random.default_rng(8))
    for k in range(3 * legs.FEET_CACHE_SIZE):
        foot_pose("right", pelvis_p, pelvis_q, Q0 + 1e-3 * k)
    assert legs._feet_of.cache_info().currsize <= legs.FEET_CACHE_SIZE
