"""The reward terms and terminations against hand-computed values, on numpy arrays and on torch tensors.

Each expected value is worked out by hand in the comment beside it, from a small case: e.g. a
0.3 m error with sigma 0.3 m gives exp(-1) = 0.36787944.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from oc_drake import spatial
from oc_drake.models import g1
from train import rewards as r

E_1 = 0.36787944117144233  # exp(-1)
E_HALF = 0.6065306597126334  # exp(-0.5)
E_QUARTER = 0.7788007830714049  # exp(-0.25)


@pytest.fixture(params=["numpy", "torch"])
def backend(request):
    return request.param


def arr(backend, x):
    a = np.asarray(x, dtype=np.float64)
    return torch.tensor(a) if backend == "torch" else a


def out(backend, y):
    """The result as numpy, after checking that it came back in the input's kind."""
    if backend == "torch":
        assert isinstance(y, torch.Tensor)
        return y.numpy()
    assert isinstance(y, np.ndarray)
    return y


def rot(axis, angle):
    """(4,) the quaternion of a rotation by ``angle`` about a coordinate axis ("x", "y" or "z")."""
    q = [math.cos(angle / 2), 0.0, 0.0, 0.0]
    q["wxyz".index(axis)] = math.sin(angle / 2)
    return q


IDENTITY = [1.0, 0.0, 0.0, 0.0]


# ---------------------------------------------------------------- quaternion helpers against oc_drake.spatial


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_rotation_angle_equals_spatial_rotation_angle_on_the_same_values(backend):
    rng = np.random.default_rng(0)
    q0 = random_quaternions(rng, 200)
    q1 = random_quaternions(rng, 200)
    # Near the identity, near a half turn, and the other sign of the same rotation.
    tiny = spatial.quat_multiply(q0[:20], np.array([math.cos(5e-9), math.sin(5e-9), 0.0, 0.0]))
    half_turn = spatial.quat_multiply(q0[:20], np.array([math.cos(math.pi / 2 - 1e-7), 0.0, 0.0, math.sin(math.pi / 2 - 1e-7)]))
    a = np.concatenate([q0, q0[:20], q0[:20], q0[:20]])
    b = np.concatenate([q1, tiny, half_turn, -q0[:20]])
    got = out(backend, r.rotation_angle(arr(backend, a), arr(backend, b)))
    np.testing.assert_allclose(got, spatial.rotation_angle(a, b), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[200:220], 1e-8, rtol=1e-6)
    np.testing.assert_allclose(got[220:240], math.pi - 2e-7, rtol=1e-12)
    np.testing.assert_allclose(got[240:], 0.0, atol=1e-15)


def test_quat_apply_and_multiply_agree_with_spatial(backend):
    rng = np.random.default_rng(1)
    q = random_quaternions(rng, 50)
    p = random_quaternions(rng, 50)
    v = rng.normal(size=(50, 3))
    got = out(backend, r.quat_apply(arr(backend, q), arr(backend, v)))
    np.testing.assert_allclose(got, np.einsum("nij,nj->ni", spatial.quat_to_rotation(q), v), atol=1e-14)
    np.testing.assert_allclose(
        out(backend, r.quat_multiply(arr(backend, q), arr(backend, p))), spatial.quat_multiply(q, p), atol=1e-15
    )


def test_yaw_quaternion_of_is_the_yaw_of_spatial(backend):
    rng = np.random.default_rng(2)
    q = random_quaternions(rng, 50)
    got = out(backend, r.yaw_quaternion_of(arr(backend, q)))
    np.testing.assert_allclose(got, spatial.yaw_quaternion(spatial.yaw_of_quat(q)), atol=1e-14)


# ---------------------------------------------------------------- tracking terms


def test_torso_position(backend):
    ref = arr(backend, [[0.0, 0.0, 0.8], [0.0, 0.0, 0.8]])
    p = arr(backend, [[0.3, 0.0, 0.8], [0.0, 0.0, 0.95]])
    # 0.3^2 / 0.3^2 = 1 -> exp(-1);  0.15^2 / 0.09 = 0.25 -> exp(-0.25)
    np.testing.assert_allclose(out(backend, r.torso_position(ref, p)), [E_1, E_QUARTER], rtol=1e-12)


def test_torso_orientation(backend):
    ref = arr(backend, [IDENTITY, IDENTITY])
    # 0.4 rad about x -> 0.4^2 / 0.4^2 = 1 -> exp(-1); 0.2 rad about z, given as -q -> 0.04 / 0.16 = 0.25
    q = arr(backend, [rot("x", 0.4), [-c for c in rot("z", 0.2)]])
    np.testing.assert_allclose(out(backend, r.torso_orientation(ref, q)), [E_1, E_QUARTER], rtol=1e-12)


def test_relative_to_anchor_moves_the_reference_onto_the_robot_anchor_in_xy_and_yaw(backend):
    # Reference anchor at (0, 0, 0.9), heading 30 deg; robot anchor at (1, 2, 0.8), heading 120 deg:
    # the reference turns by 90 deg and its anchor goes to (1, 2, 0.9) (its own height kept).
    # A body 0.5 m ahead of the reference anchor: R(30 deg) (0.5, 0, 0) = (0.4330127, 0.25, 0);
    # carried: (1, 2, 0.9) + R(120 deg) (0.5, 0, 0) = (1 - 0.25, 2 + 0.4330127, 0.9).
    ref_anchor_p = arr(backend, [[0.0, 0.0, 0.9]])
    ref_anchor_q = arr(backend, [rot("z", math.radians(30))])
    ref_body_p = arr(backend, [[[0.4330127018922193, 0.25, 0.9]]])
    ref_body_q = arr(backend, [[rot("x", 0.1)]])
    anchor_p = arr(backend, [[1.0, 2.0, 0.8]])
    anchor_q = arr(backend, [rot("z", math.radians(120))])
    p, q = r.relative_to_anchor(ref_anchor_p, ref_anchor_q, ref_body_p, ref_body_q, anchor_p, anchor_q)
    np.testing.assert_allclose(out(backend, p), [[[0.75, 2.4330127018922193, 0.9]]], atol=1e-12)
    # q_rel = R_z(90 deg) R_x(0.1)
    np.testing.assert_allclose(out(backend, q), [[spatial.quat_multiply(rot("z", math.pi / 2), rot("x", 0.1))]], atol=1e-12)


def test_local_body_position(backend):
    # Reference anchor (0, 0, 0.9), no yaw; robot anchor (1, 2, 0.8), yaw 90 deg.
    # Reference bodies (0.5, 0, 0.9) and (0, 0.2, 0.5): offsets (0.5, 0, 0) and (0, 0.2, -0.4) from the
    # anchor, turned by 90 deg: (0, 0.5, 0) and (-0.2, 0, -0.4), from (1, 2, 0.9): (1, 2.5, 0.9) and (0.8, 2, 0.5).
    # Robot bodies (1, 2.5, 0.6) and (0.8, 2, 0.5): squared errors 0.09 and 0, mean 0.045 -> 0.5 -> exp(-0.5).
    args = dict(
        ref_anchor_position=arr(backend, [[0.0, 0.0, 0.9]]),
        ref_anchor_quaternion=arr(backend, [IDENTITY]),
        ref_body_positions=arr(backend, [[[0.5, 0.0, 0.9], [0.0, 0.2, 0.5]]]),
        anchor_position=arr(backend, [[1.0, 2.0, 0.8]]),
        anchor_quaternion=arr(backend, [rot("z", math.pi / 2)]),
    )
    robot = arr(backend, [[[1.0, 2.5, 0.6], [0.8, 2.0, 0.5]]])
    np.testing.assert_allclose(out(backend, r.local_body_position(**args, body_positions=robot)), [E_HALF], rtol=1e-12)
    exact = arr(backend, [[[1.0, 2.5, 0.9], [0.8, 2.0, 0.5]]])
    np.testing.assert_allclose(out(backend, r.local_body_position(**args, body_positions=exact)), [1.0], rtol=1e-12)


def test_local_body_position_ignores_where_the_reference_stands_and_faces(backend):
    """A property: moving the whole reference in x, y and yaw leaves the relative terms as they were.

    Exact when the robot's anchor differs from the reference's by a turn about z (then the heading
    of ``q_a conj(q_a^ref)`` is the difference of the two headings); the anchors here do.
    """
    rng = np.random.default_rng(3)
    n, b = 20, 5
    ref_anchor_p = rng.normal(size=(n, 3))
    ref_anchor_q = random_quaternions(rng, n)
    ref_body_p = ref_anchor_p[:, None, :] + 0.3 * rng.normal(size=(n, b, 3))
    ref_body_q = random_quaternions(rng, n * b).reshape(n, b, 4)
    anchor_p = rng.normal(size=(n, 3))
    anchor_q = spatial.quat_multiply(spatial.yaw_quaternion(rng.uniform(-np.pi, np.pi, size=n)), ref_anchor_q)
    body_p = anchor_p[:, None, :] + 0.3 * rng.normal(size=(n, b, 3))
    body_q = random_quaternions(rng, n * b).reshape(n, b, 4)
    yaw = rng.uniform(-np.pi, np.pi, size=n)
    shift = np.concatenate([rng.normal(size=(n, 2)), np.zeros((n, 1))], axis=-1)
    R = spatial.yaw_rotation(yaw)
    q_yaw = spatial.yaw_quaternion(yaw)
    moved_anchor_p = np.einsum("nij,nj->ni", R, ref_anchor_p) + shift
    moved_body_p = np.einsum("nij,nbj->nbi", R, ref_body_p) + shift[:, None, :]
    moved_anchor_q = spatial.quat_multiply(q_yaw, ref_anchor_q)
    moved_body_q = spatial.quat_multiply(q_yaw[:, None, :], ref_body_q)

    def terms(ap, aq, bp, bq):
        a = [arr(backend, x) for x in (ap, aq, bp, bq, anchor_p, anchor_q, body_p, body_q)]
        pos = r.local_body_position(a[0], a[1], a[2], a[4], a[5], a[6])
        ori = r.local_body_orientation(a[1], a[3], a[5], a[7])
        return out(backend, pos), out(backend, ori)

    before = terms(ref_anchor_p, ref_anchor_q, ref_body_p, ref_body_q)
    after = terms(moved_anchor_p, moved_anchor_q, moved_body_p, moved_body_q)
    np.testing.assert_allclose(after[0], before[0], rtol=1e-10)
    np.testing.assert_allclose(after[1], before[1], rtol=1e-10)
    assert np.all(before[0] < 1.0) and np.all(before[1] < 1.0)  # the case is not trivially perfect


def test_local_body_orientation(backend):
    # Robot anchor turned 90 deg about z from the reference's: each reference body turns with it.
    # Body 1: reference identity -> carried R_z(90); robot R_z(90) R_x(0.4) -> error 0.4 rad.
    # Body 2: reference R_x(0.2) -> carried R_z(90) R_x(0.2); robot the same -> error 0.
    # mean 0.16 / 2 = 0.08, over 0.4^2 -> 0.5 -> exp(-0.5).
    yaw90 = rot("z", math.pi / 2)
    got = r.local_body_orientation(
        arr(backend, [IDENTITY]),
        arr(backend, [[IDENTITY, rot("x", 0.2)]]),
        arr(backend, [yaw90]),
        arr(backend, [[spatial.quat_multiply(yaw90, rot("x", 0.4)), spatial.quat_multiply(yaw90, rot("x", 0.2))]]),
    )
    np.testing.assert_allclose(out(backend, got), [E_HALF], rtol=1e-12)


def test_wrist_position_and_orientation(backend):
    ref_p = arr(backend, [[[0.3, 0.2, 1.0], [0.3, -0.2, 1.0]]])
    p = arr(backend, [[[0.3, 0.2, 0.7], [0.3, -0.2, 1.0]]])
    # squared errors 0.09 and 0, mean 0.045, over 0.09 -> exp(-0.5)
    np.testing.assert_allclose(out(backend, r.wrist_position(ref_p, p)), [E_HALF], rtol=1e-12)
    ref_q = arr(backend, [[IDENTITY, IDENTITY]])
    q = arr(backend, [[rot("y", 0.4), IDENTITY]])
    # squared angles 0.16 and 0, mean 0.08, over 0.16 -> exp(-0.5)
    np.testing.assert_allclose(out(backend, r.wrist_orientation(ref_q, q)), [E_HALF], rtol=1e-12)


def test_object_position_and_orientation(backend):
    # 0.3 m and 0.3 rad, both with sigma 0.3 -> exp(-1)
    got_p = r.object_position(arr(backend, [[1.0, 0.0, 0.5]]), arr(backend, [[1.0, 0.3, 0.5]]))
    got_q = r.object_orientation(arr(backend, [rot("z", 0.1)]), arr(backend, [rot("z", 0.4)]))
    np.testing.assert_allclose(out(backend, got_p), [E_1], rtol=1e-12)
    np.testing.assert_allclose(out(backend, got_q), [E_1], rtol=1e-12)


def test_interaction_position(backend):
    # Left hand (0, 0, 1), object (0.2, 0, 1): offset (0.2, 0, 0); the reference's offset (0.3, 0, 0):
    # 0.1 m apart, sigma 0.1 -> exp(-1). The right hand's offset matches the reference's -> 1.
    # Mean (1 + exp(-1)) / 2 = 0.68393972.
    got = r.interaction_position(
        ref_hand_positions=arr(backend, [[[5.0, 0.0, 1.0], [5.3, 0.5, 1.0]]]),
        ref_object_position=arr(backend, [[5.3, 0.0, 1.0]]),
        hand_positions=arr(backend, [[[0.0, 0.0, 1.0], [0.2, 0.5, 1.0]]]),
        object_position=arr(backend, [[0.2, 0.0, 1.0]]),
    )
    np.testing.assert_allclose(out(backend, got), [(1 + E_1) / 2], rtol=1e-12)


def test_interaction_orientation_compares_the_hand_to_object_angles(backend):
    # Left: hand identity, object 0.5 rad about z (angle 0.5); reference 0.2 rad (angle 0.2):
    # 0.3 apart, sigma 0.3 -> exp(-1). Right: hand = object in both -> 1. Mean (1 + exp(-1)) / 2.
    got = r.interaction_orientation(
        ref_hand_quaternions=arr(backend, [[IDENTITY, rot("z", 0.2)]]),
        ref_object_quaternion=arr(backend, [rot("z", 0.2)]),
        hand_quaternions=arr(backend, [[IDENTITY, rot("z", 0.5)]]),
        object_quaternion=arr(backend, [rot("z", 0.5)]),
    )
    np.testing.assert_allclose(out(backend, got), [(1 + E_1) / 2], rtol=1e-12)
    # The paper's scalar form: 0.3 rad about x against 0.3 rad about y is no error at all.
    axis_blind = r.interaction_orientation(
        arr(backend, [[rot("y", 0.3)]]), arr(backend, [IDENTITY]), arr(backend, [[rot("x", 0.3)]]), arr(backend, [IDENTITY])
    )
    np.testing.assert_allclose(out(backend, axis_blind), [1.0], rtol=1e-12)


def test_contact_matching(backend):
    # One label of four differs: MSE 0.25 -> exp(-0.25); all four differ: MSE 1 -> exp(-1).
    c = np.array([[True, True, False, False], [True, True, True, True]])
    ref = np.array([[True, False, False, False], [False, False, False, False]])
    given = (torch.tensor(c), torch.tensor(ref)) if backend == "torch" else (c, ref)
    np.testing.assert_allclose(out(backend, r.contact_matching(*given)), [E_QUARTER, E_1], rtol=1e-12)


# ---------------------------------------------------------------- penalties


def test_action_rate(backend):
    a = arr(backend, [[1.0, 2.0, 0.0], [0.5, 0.5, 0.5]])
    prev = arr(backend, [[0.0, 0.0, 0.0], [0.5, -0.5, 0.5]])
    # 1 + 4 = 5; 1^2 = 1
    np.testing.assert_allclose(out(backend, r.action_rate(a, prev)), [5.0, 1.0], rtol=1e-12)


def test_elbow_wrist_torque_counts_only_the_elbows_and_wrists(backend):
    assert set(r.ELBOW_WRIST_JOINTS) == {
        f"{side}_{j}_joint" for side in ("left", "right") for j in ("elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
    }
    tau = np.zeros((1, 29))
    tau[0, g1.JOINT_INDEX["left_elbow_joint"]] = 2.0
    tau[0, g1.JOINT_INDEX["right_wrist_yaw_joint"]] = -3.0
    tau[0, g1.JOINT_INDEX["left_hip_pitch_joint"]] = 10.0  # not counted
    # 2^2 + 3^2 = 13
    got = r.joint_torque_squared(arr(backend, tau), r.RewardConfig().torque_joint_indices)
    np.testing.assert_allclose(out(backend, got), [13.0], rtol=1e-12)


def test_joint_limit_against_the_soft_limits(backend):
    lower, upper = np.full(29, -1.0), np.full(29, 1.0)
    lower[0], upper[0] = 0.0, 2.0
    # factor 0.9: [-1, 1] -> [-0.9, 0.9]; [0, 2] -> [0.1, 1.9]
    soft_lo, soft_hi = r.soft_joint_limits(arr(backend, lower), arr(backend, upper), 0.9)
    np.testing.assert_allclose(out(backend, soft_lo)[:2], [0.1, -0.9], rtol=1e-12)
    np.testing.assert_allclose(out(backend, soft_hi)[:2], [1.9, 0.9], rtol=1e-12)
    q = np.zeros((2, 29))
    q[0, 0], q[0, 1], q[0, 2] = 0.05, 0.95, -1.0  # 0.05 below, 0.05 above, 0.1 below
    q[1, 0], q[1, 1] = 1.0, 0.85  # inside
    np.testing.assert_allclose(out(backend, r.joint_limit(arr(backend, q), soft_lo, soft_hi)), [0.2, 0.0], atol=1e-12)


def test_foot_slip_counts_feet_in_contact(backend):
    v = arr(backend, [[[0.3, 0.4, 5.0], [1.0, 0.0, 0.0]]])
    # left in contact: |(0.3, 0.4)| = 0.5 (the vertical 5 m/s ignored); right in the air: 0
    contact = np.array([[True, False]])
    got = r.foot_slip(v, torch.tensor(contact) if backend == "torch" else contact)
    np.testing.assert_allclose(out(backend, got), [0.5], rtol=1e-12)


# ---------------------------------------------------------------- the sum


def perfect_inputs(backend, n=2):
    """A state that tracks its reference exactly, with no penalty."""
    rng = np.random.default_rng(4)
    q = random_quaternions(rng, 4 * n).reshape(n, 4, 4)
    p = rng.normal(size=(n, 6, 3))
    lower, upper = g1.joint_limits()
    z = np.zeros((n, 29))
    values = dict(
        anchor_position=p[:, 0],
        anchor_quaternion=q[:, 0],
        body_positions=p[:, 1:4],
        body_quaternions=np.stack([q[:, 0], q[:, 1], q[:, 2]], axis=1),
        hand_positions=p[:, 4:6],
        hand_quaternions=q[:, 1:3],
        object_position=p[:, 5] + 1.0,
        object_quaternion=q[:, 3],
        contacts=np.ones((n, 4)),
        actions=np.ones((n, 29)),
        previous_actions=np.ones((n, 29)),
        joint_torques=z,
        joint_positions=z + (lower + upper) / 2,
        joint_lower=lower,
        joint_upper=upper,
        foot_velocities=np.zeros((n, 2, 3)),
        foot_contacts=np.ones((n, 2)),
    )
    for k in ("anchor_position", "anchor_quaternion", "body_positions", "body_quaternions", "hand_positions"):
        values["ref_" + k] = values[k]
    values.update(
        ref_hand_quaternions=values["hand_quaternions"],
        ref_object_position=values["object_position"],
        ref_object_quaternion=values["object_quaternion"],
        ref_contacts=values["contacts"],
    )
    return {k: arr(backend, v) for k, v in values.items()}


def test_a_perfect_tick_earns_the_sum_of_the_tracking_weights_times_the_step(backend):
    breakdown = r.compute_rewards(r.RewardConfig(), r.RewardInputs(**perfect_inputs(backend)))
    # 4 x 0.2 + 4 x 0.4 + 2 x 1.0 + 1.0 = 5.4, times 0.02 s = 0.108
    np.testing.assert_allclose(out(backend, breakdown.total), [0.108, 0.108], rtol=1e-12)
    assert set(breakdown.terms) == set(r.TERMS) == set(breakdown.weighted)
    for name in r.TRACKING_TERMS:
        np.testing.assert_allclose(out(backend, breakdown.terms[name]), 1.0, rtol=1e-12)
    for name in r.PENALTY_TERMS:
        np.testing.assert_allclose(out(backend, breakdown.terms[name]), 0.0, atol=1e-12)


def test_the_total_is_the_weighted_sum_of_the_terms(backend):
    values = perfect_inputs(backend)
    values["previous_actions"] = values["previous_actions"] * 0.0  # action rate 29 (29 ones)
    values["object_position"] = values["object_position"] + arr(backend, [0.3, 0.0, 0.0])  # object term exp(-1)
    breakdown = r.compute_rewards(r.RewardConfig(step_dt_s=1.0), r.RewardInputs(**values))
    np.testing.assert_allclose(out(backend, breakdown.terms["action_rate"]), 29.0, rtol=1e-12)
    np.testing.assert_allclose(out(backend, breakdown.terms["object_position"]), E_1, rtol=1e-12)
    # The hands' offsets to the object also moved by 0.3 m: interaction exp(-0.3^2 / 0.1^2) = exp(-9).
    np.testing.assert_allclose(out(backend, breakdown.terms["interaction_position"]), math.exp(-9), rtol=1e-12)
    expected = 5.4 - 1.0 + E_1 - 0.4 + 0.4 * math.exp(-9) - 0.1 * 29
    np.testing.assert_allclose(out(backend, breakdown.total), expected, rtol=1e-12)
    np.testing.assert_allclose(out(backend, breakdown.weighted["action_rate"]), -2.9, rtol=1e-12)


def test_float32_tensors_stay_float32_on_their_device():
    t = r.torso_position(torch.zeros(3, 3, dtype=torch.float32), torch.full((3, 3), 0.3, dtype=torch.float32))
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float32
    # A numpy argument beside a tensor follows the tensor.
    mixed = r.torso_position(np.zeros((3, 3)), torch.full((3, 3), 0.1, dtype=torch.float32))
    assert isinstance(mixed, torch.Tensor) and mixed.dtype == torch.float32


def test_config_rejects_bad_values_naming_the_field():
    with pytest.raises(ValueError, match="torso_position.sigma"):
        r.RewardConfig(torso_position=r.ExpTerm(0.2, 0.0))
    with pytest.raises(ValueError, match="torque_joints.*'elbow'"):
        r.RewardConfig(torque_joints=("elbow",))
    with pytest.raises(ValueError, match="soft_limit_factor.*1.5"):
        r.RewardConfig(soft_limit_factor=1.5)
    with pytest.raises(ValueError, match="anchor_position: expected shape"):
        r.torso_position(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(KeyError, match="nope"):
        r.RewardConfig().weight("nope")


def test_the_default_config_is_the_papers_table():
    c = r.RewardConfig()
    table = {
        "torso_position": (0.2, 0.3), "torso_orientation": (0.2, 0.4), "local_body_position": (0.2, 0.3),
        "local_body_orientation": (0.2, 0.4), "wrist_position": (0.4, 0.3), "wrist_orientation": (0.4, 0.4),
        "object_position": (1.0, 0.3), "object_orientation": (1.0, 0.3), "contact_matching": (1.0, 1.0),
    }  # fmt: skip
    for name, (weight, sigma) in table.items():
        assert (getattr(c, name).weight, getattr(c, name).sigma) == (weight, sigma), name
    assert c.interaction_position.weight == c.interaction_orientation.weight == 0.4
    penalties = {"action_rate": -0.1, "elbow_wrist_torque": -5e-3, "joint_limit": -10.0, "foot_slip": -0.1}
    assert {k: c.weight(k) for k in penalties} == penalties


# ---------------------------------------------------------------- terminations


def test_pelvis_tilt_is_the_angle_of_the_pelvis_z_axis_from_world_z(backend):
    rng = np.random.default_rng(5)
    q = random_quaternions(rng, 100)
    expected = np.arccos(np.clip(spatial.quat_to_rotation(q)[:, 2, 2], -1.0, 1.0))
    np.testing.assert_allclose(out(backend, r.pelvis_tilt(arr(backend, q))), expected, atol=1e-7)


def test_terminations(backend):
    c = r.TerminationConfig()  # 0.3 m, 1.0 rad, 0.5 m
    pelvis_p = arr(backend, [[0, 0, 0.25], [0, 0, 0.7], [0, 0, 0.7], [0, 0, 0.7]])
    pelvis_q = arr(backend, [IDENTITY, IDENTITY, rot("x", 1.2), rot("y", 0.8)])
    obj = arr(backend, [[1.0, 0, 0.5], [1.6, 0, 0.5], [1.0, 0.4, 0.5], [1.0, 0, 0.5]])
    ref = arr(backend, [[1.0, 0, 0.5]] * 4)
    t = r.compute_terminations(c, pelvis_p, pelvis_q, obj, ref)
    # low pelvis; object 0.6 m off; tilted 1.2 rad; upright enough (0.8 rad) with the object 0 m off
    assert out(backend, t.fall).tolist() == [True, False, True, False]
    assert out(backend, t.object_far).tolist() == [False, True, False, False]
    assert out(backend, t.done).tolist() == [True, True, True, False]
    with pytest.raises(ValueError, match="min_pelvis_height.*-1"):
        r.TerminationConfig(min_pelvis_height=-1.0)
