"""Contact flow: invariance, offsets, flags, the end-of-reference hold, batching, layout."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.contact_flow import (
    FLOW_SIZE,
    FRAME_LAYOUT,
    FRAME_SIZE,
    OFFSETS,
    ContactFlow,
    FlowTargets,
    sample_contact_flow,
    sample_flow_vector,
)
from oc_drake.models import g1
from oc_drake.reference import Keyframe, Phase, Reference, build_reference, reference_from_arrays
from oc_drake.spatial import quat_multiply, quat_to_rotation, rotation_from_6d, rotation_to_6d, yaw_quaternion, yaw_rotation

Q0 = g1.NOMINAL_POSES["knees_bent"]


def _reference(rng: np.random.Generator, T: int = 120) -> Reference:
    """A reference with distinct poses and random flags at every frame."""
    quats = np.array([quat_multiply(yaw_quaternion(0.02 * k), [np.cos(0.05), np.sin(0.05), 0, 0]) for k in range(T)])
    return reference_from_arrays(
        pelvis_position=np.column_stack([0.01 * np.arange(T), 0.005 * np.arange(T), np.full(T, 0.75)]),
        pelvis_quaternion=quats,
        joint_positions=Q0 + rng.uniform(-0.3, 0.3, (T, 29)),
        contacts=rng.random((T, 4)) > 0.5,
    )


def _torso(rng):
    R = yaw_rotation(rng.uniform(-np.pi, np.pi)) @ quat_to_rotation(np.array([np.cos(0.1), 0.0, np.sin(0.1), 0.0]))
    return rng.normal(size=3), R


def _moved(ref: Reference, yaw: float, shift: np.ndarray) -> Reference:
    q = yaw_quaternion(yaw)
    Rz = yaw_rotation(yaw)
    return reference_from_arrays(
        pelvis_position=ref.pelvis_position @ Rz.T + shift,
        pelvis_quaternion=np.array([quat_multiply(q, p) for p in ref.pelvis_quaternion]),
        joint_positions=ref.joint_positions,
        contacts=ref.contacts,
    )


@pytest.mark.parametrize("seed", range(10))
def test_flow_is_invariant_to_moving_the_world_about_z(seed):
    rng = np.random.default_rng(seed)
    ref = _reference(rng)
    p, R = _torso(rng)
    yaw, shift = rng.uniform(-np.pi, np.pi), np.array([*rng.uniform(-5, 5, 2), rng.uniform(-0.5, 0.5)])
    Rz = yaw_rotation(yaw)
    moved = _moved(ref, yaw, shift)
    for tick in (0, 7, 60, 119, 150):
        a = sample_contact_flow(ref, tick, (p, R)).as_vector()
        b = sample_contact_flow(moved, tick, (Rz @ p + shift, Rz @ R)).as_vector()
        np.testing.assert_allclose(a, b, atol=1e-9, rtol=0)


def test_offsets_index_the_right_frames_and_flags_are_copied_exactly():
    rng = np.random.default_rng(1)
    ref = _reference(rng)
    p, R = np.zeros(3), np.eye(3)  # world = torso-yaw frame
    tick = 20
    flow = sample_contact_flow(ref, tick, (p, R))
    for i, k in enumerate(OFFSETS):
        frame = tick + k
        np.testing.assert_allclose(flow.torso_position[i], ref.body_positions[frame, 0], atol=1e-15)
        np.testing.assert_allclose(flow.hand_positions[i], ref.body_positions[frame, 1:3], atol=1e-15)
        np.testing.assert_allclose(flow.foot_positions[i], ref.body_positions[frame, 3:5], atol=1e-15)
        np.testing.assert_allclose(flow.torso_rotation[i], rotation_to_6d(ref.body_rotations[frame, 0]), atol=1e-15)
        np.testing.assert_array_equal(flow.contacts[i], ref.contacts[frame].astype(float))


def test_targets_are_expressed_in_the_torso_yaw_frame():
    rng = np.random.default_rng(2)
    ref = _reference(rng)
    p, R = _torso(rng)
    yaw = np.arctan2(R[1, 0], R[0, 0])
    flow = sample_contact_flow(ref, 5, (p, R))
    Ry = yaw_rotation(yaw)
    frame = 5 + OFFSETS[3]
    np.testing.assert_allclose(flow.hand_positions[3, 1], Ry.T @ (ref.body_positions[frame, 2] - p), atol=1e-12)
    np.testing.assert_allclose(rotation_from_6d(flow.foot_rotations[3, 0]), Ry.T @ ref.body_rotations[frame, 3], atol=1e-12)


def test_past_the_end_the_last_frame_is_held():
    rng = np.random.default_rng(3)
    ref = _reference(rng, T=30)
    flow = sample_contact_flow(ref, 25, (np.zeros(3), np.eye(3)))
    expected = [min(25 + k, 29) for k in OFFSETS]
    for i, frame in enumerate(expected):
        np.testing.assert_allclose(flow.torso_position[i], ref.body_positions[frame, 0], atol=1e-15)
        np.testing.assert_array_equal(flow.contacts[i], ref.contacts[frame].astype(float))
    far = sample_contact_flow(ref, 500, (np.zeros(3), np.eye(3)))
    np.testing.assert_allclose(far.torso_position, np.repeat(ref.body_positions[29:30, 0], 11, axis=0), atol=1e-15)


def test_batched_sampling_equals_one_at_a_time():
    rng = np.random.default_rng(4)
    refs = [_reference(rng, T=int(n)) for n in rng.integers(20, 140, 300)]
    targets = FlowTargets.stack(refs)
    ticks = rng.integers(-5, 160, len(refs))
    torsos = [_torso(rng) for _ in refs]
    P = np.array([t[0] for t in torsos])
    R = np.array([t[1] for t in torsos])
    batch = sample_flow_vector(targets, ticks, P, R)
    assert batch.shape == (300, FLOW_SIZE)
    for n in range(0, 300, 37):
        np.testing.assert_array_equal(batch[n], sample_contact_flow(refs[n], int(ticks[n]), torsos[n]).as_vector())


def _flow_by_hand(ref: Reference, tick: int, p: np.ndarray, R: np.ndarray) -> ContactFlow:
    """The flow of one env written out from its definition: frame clamp(tick + k), R_z(yaw)^T (p_W - p_WT), R_z(yaw)^T R_W."""
    Ry = yaw_rotation(np.arctan2(R[1, 0], R[0, 0]))
    frames = [min(max(tick + k, 0), ref.num_frames - 1) for k in OFFSETS]
    positions = np.array([(ref.body_positions[f] - p) @ Ry for f in frames])  # (11, 5, 3): rows times Ry = Ry^T applied
    rotations = np.array([[rotation_to_6d(Ry.T @ Rb) for Rb in ref.body_rotations[f]] for f in frames])  # (11, 5, 6)
    return ContactFlow(
        torso_position=positions[:, 0],
        torso_rotation=rotations[:, 0],
        hand_positions=positions[:, 1:3],
        hand_rotations=rotations[:, 1:3],
        foot_positions=positions[:, 3:5],
        foot_rotations=rotations[:, 3:5],
        contacts=ref.contacts[frames].astype(float),
    )


@pytest.mark.parametrize("n_envs", [1, 2, 63, 64, 65, 129])
def test_batched_sampling_at_every_batch_size_matches_the_definition(n_envs):
    """Batches smaller than, equal to and a little past the sampler's blocks of envs: every env as by hand."""
    rng = np.random.default_rng(10 + n_envs)
    refs = [_reference(rng, T=int(t)) for t in rng.integers(20, 70, n_envs)]
    ticks = rng.integers(-5, 80, n_envs)
    torsos = [_torso(rng) for _ in refs]
    P, R = np.array([t[0] for t in torsos]), np.array([t[1] for t in torsos])
    batch = sample_flow_vector(FlowTargets.stack(refs), ticks, P, R)
    assert batch.shape == (n_envs, FLOW_SIZE)
    for n in range(n_envs):
        expected = _flow_by_hand(refs[n], int(ticks[n]), P[n], R[n]).as_vector()
        np.testing.assert_allclose(batch[n], expected, atol=1e-12, rtol=0)
        np.testing.assert_array_equal(batch[n, -4:], expected[-4:])  # the last offset's flags, copied


def test_one_reference_at_many_ticks_matches_one_tick_at_a_time():
    """The plan's case (`flow_along`): one packed reference, a batch of ticks and torsos, bit for bit as one at a time."""
    rng = np.random.default_rng(6)
    ref = _reference(rng, T=90)
    targets = FlowTargets.from_reference(ref)
    ticks = np.arange(-3, 140)
    torsos = [_torso(rng) for _ in ticks]
    P, R = np.array([t[0] for t in torsos]), np.array([t[1] for t in torsos])
    batch = sample_flow_vector(targets, ticks, P, R)
    for i, tick in enumerate(ticks):
        np.testing.assert_array_equal(batch[i], sample_flow_vector(targets, int(tick), P[i], R[i]))
        if i % 20 == 0:
            np.testing.assert_allclose(batch[i], _flow_by_hand(ref, int(tick), P[i], R[i]).as_vector(), atol=1e-12, rtol=0)
    grid = sample_flow_vector(targets, ticks.reshape(11, 13), P.reshape(11, 13, 3), R.reshape(11, 13, 3, 3))
    np.testing.assert_array_equal(grid.reshape(-1, FLOW_SIZE), batch)


def test_vector_layout_round_trips_and_matches_the_frame_layout():
    rng = np.random.default_rng(5)
    v = rng.normal(size=(2, 3, FLOW_SIZE))
    np.testing.assert_array_equal(ContactFlow.from_vector(v).as_vector(), v)
    assert sum(size for _, size in FRAME_LAYOUT) == FRAME_SIZE == 49 and FLOW_SIZE == 539
    flow = ContactFlow.from_vector(np.arange(FLOW_SIZE, dtype=float))
    assert flow.torso_position[1, 0] == FRAME_SIZE  # offset 1 starts one frame in
    assert flow.contacts[0, 0] == 45 and flow.hand_positions[0, 1, 0] == 18
    with pytest.raises(ValueError, match="539"):
        ContactFlow.from_vector(np.zeros(538))


def test_flow_of_a_planned_reference_starts_at_the_robot():
    """A plan built from where the robot stands gives offset-0 targets where its bodies are."""
    start = Keyframe(np.array([1.0, 2.0, 0.757]), yaw_quaternion(0.5), Q0)
    ref = build_reference(
        start, [Phase("walk", Keyframe(np.array([1.5, 2.0, 0.757]), yaw_quaternion(0.5), Q0), (False, False, True, True))]
    )
    p, R = ref.body_positions[0, 0], ref.body_rotations[0, 0]
    flow = sample_contact_flow(ref, 0, (p, R))
    np.testing.assert_allclose(flow.torso_position[0], 0.0, atol=1e-12)
    yaw_only = yaw_rotation(np.arctan2(R[1, 0], R[0, 0])).T @ R
    np.testing.assert_allclose(flow.torso_rotation[0], rotation_to_6d(yaw_only), atol=1e-12)
