"""The observation layout: every block sits where `ObservationSpec` says; history; critic extras."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.contact_flow import FLOW_SIZE, sample_contact_flow
from oc_drake.models import g1
from oc_drake.observation import (
    CRITIC_BLOCKS,
    FRAME_BLOCKS,
    FRAME_OBS_SIZE,
    HISTORY,
    ObjectPose,
    ObservationSpec,
    body_poses_from_state,
    critic_extras,
    frame_observation,
    initial_history,
    no_object,
    policy_observation,
    push_history,
)
from oc_drake.reference import Keyframe, Phase, build_reference
from oc_drake.spatial import quat_to_rotation, rotation_to_6d, yaw_quaternion, yaw_rotation
from oc_drake.state import RobotState

SPEC = ObservationSpec()


def _state(rng) -> RobotState:
    return RobotState(
        base_position=np.array([1.0, -0.5, 0.75]),
        base_quaternion=yaw_quaternion(0.7),
        base_linear_velocity=rng.normal(size=3),
        base_angular_velocity=rng.normal(size=3),
        joint_positions=g1.NOMINAL_POSES["knees_bent"] + rng.uniform(-0.2, 0.2, 29),
        joint_velocities=rng.normal(size=29),
    )


def _object() -> ObjectPose:
    return ObjectPose(np.array([1.8, -0.2, 0.15]), yaw_quaternion(0.2), np.array([0.15, 0.2, 0.1]), np.array(1.0))


def test_sizes_match_the_paper():
    assert FRAME_OBS_SIZE == 12 + 3 + 3 + 29 + 29 + 29 + 3 + 6 + 24 == 138
    assert SPEC.policy_size == 539 + 5 * 138 == 1229
    assert SPEC.critic_size == 1229 + 12
    blocks = SPEC.blocks
    assert blocks[0].start == 0 and blocks[-1].start + blocks[-1].size == SPEC.critic_size
    for a, b in zip(blocks[:-1], blocks[1:], strict=True):
        assert b.start == a.start + a.size  # contiguous, no gaps, no overlaps
    assert len({b.name for b in blocks}) == len(blocks)
    with pytest.raises(KeyError, match="no observation block"):
        SPEC.block("history[9].gravity")


def test_every_block_sits_where_the_spec_says():
    rng = np.random.default_rng(0)
    state = _state(rng)
    bodies = body_poses_from_state(state)
    action = rng.normal(size=29)
    frame = frame_observation(state, bodies, _object(), action)
    older = rng.normal(size=(HISTORY, FRAME_OBS_SIZE))
    history = push_history(older, frame)
    ref = build_reference(
        Keyframe(state.base_position, state.base_quaternion, state.joint_positions),
        [
            Phase(
                "hold",
                Keyframe(state.base_position, state.base_quaternion, state.joint_positions),
                (False, False, True, True),
                0.1,
            )
        ],
    )
    flow = sample_contact_flow(ref, 0, bodies.torso).as_vector()
    obs = policy_observation(flow, history)
    critic = np.concatenate([obs, critic_extras(state, bodies, flow)])
    assert obs.shape == (SPEC.policy_size,) and critic.shape == (SPEC.critic_size,)

    def block(name):
        return critic[SPEC.block(name).slice]

    np.testing.assert_array_equal(critic[SPEC.flow_slice], flow)
    np.testing.assert_array_equal(block("contact_flow[10].contacts"), flow[-4:])
    np.testing.assert_array_equal(block("history[0].last_action"), action)
    np.testing.assert_array_equal(block("history[0].joint_velocities"), state.joint_velocities)
    np.testing.assert_allclose(block("history[0].joint_positions"), state.joint_positions - g1.NOMINAL_POSES["knees_bent"])
    R_WB = quat_to_rotation(state.base_quaternion)
    np.testing.assert_allclose(block("history[0].gravity"), R_WB.T @ [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(block("history[0].base_angular_velocity"), R_WB.T @ state.base_angular_velocity, atol=1e-15)
    p_WT, R_WT = bodies.torso
    Ry = yaw_rotation(np.arctan2(R_WT[1, 0], R_WT[0, 0]))
    ee = block("history[0].end_effector_positions").reshape(4, 3)
    np.testing.assert_allclose(ee[1], Ry.T @ (bodies.positions[2] - p_WT), atol=1e-12)  # right hand
    np.testing.assert_allclose(block("history[0].object_position"), Ry.T @ (_object().position - p_WT), atol=1e-12)
    np.testing.assert_allclose(
        block("history[0].object_rotation"), rotation_to_6d(Ry.T @ quat_to_rotation(_object().quaternion)), atol=1e-12
    )
    corners = block("history[0].object_corners").reshape(8, 3)
    centre = Ry.T @ (_object().position - p_WT)
    np.testing.assert_allclose(corners.mean(axis=0), centre, atol=1e-12)
    for i in range(1, HISTORY):
        np.testing.assert_array_equal(
            critic[
                SPEC.block(f"history[{i}].end_effector_positions").start : SPEC.block(f"history[{i}].object_corners").slice.stop
            ],
            older[i - 1],
        )
    # Robot at its offset-0 target: zero torso errors, identity rotation error.
    np.testing.assert_allclose(block("critic.torso_position_error"), 0.0, atol=1e-12)
    np.testing.assert_allclose(block("critic.torso_rotation_error"), [1, 0, 0, 0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(block("critic.base_linear_velocity"), R_WB.T @ state.base_linear_velocity, atol=1e-15)
    assert [n for n, _ in CRITIC_BLOCKS] == ["torso_position_error", "torso_rotation_error", "base_linear_velocity"]
    assert [n for n, _ in FRAME_BLOCKS][0] == "end_effector_positions"


def test_object_corners_span_the_box():
    rng = np.random.default_rng(1)
    state = _state(rng)
    frame = frame_observation(state, body_poses_from_state(state), _object(), np.zeros(29))
    block = SPEC.block("history[0].object_corners")
    corners = frame[block.start - FLOW_SIZE : block.start - FLOW_SIZE + block.size].reshape(8, 3)
    # Corners are ordered (sx, sy, sz) over {-1, 1}^3: corners 4, 2, 1 differ from corner 0 along x, y, z.
    edges = np.linalg.norm(corners[[4, 2, 1]] - corners[0], axis=1)
    np.testing.assert_allclose(edges, [0.3, 0.4, 0.2], atol=1e-12)


def test_no_object_gives_zero_object_blocks():
    rng = np.random.default_rng(2)
    state = _state(rng)
    frame = frame_observation(state, body_poses_from_state(state), no_object(), np.zeros(29))
    start = SPEC.block("history[0].object_position").start - FLOW_SIZE
    assert np.all(frame[start:] == 0.0)


def test_history_shifts_newest_first():
    frames = [np.full(FRAME_OBS_SIZE, float(i)) for i in range(8)]
    h = initial_history(frames[0])
    assert h.shape == (HISTORY, FRAME_OBS_SIZE) and np.all(h == 0)
    for f in frames[1:]:
        h = push_history(h, f)
    np.testing.assert_array_equal(h[:, 0], [7, 6, 5, 4, 3])


def test_batch_equals_single():
    rng = np.random.default_rng(3)
    states = [_state(rng) for _ in range(4)]
    batched = RobotState(*[np.stack([getattr(s, f) for s in states]) for f in RobotState.__dataclass_fields__])
    bodies = body_poses_from_state(batched)
    obj = ObjectPose(
        np.tile(_object().position, (4, 1)),
        np.tile(_object().quaternion, (4, 1)),
        np.tile(_object().half_extents, (4, 1)),
        np.ones(4),
    )
    actions = rng.normal(size=(4, 29))
    frames = frame_observation(batched, bodies, obj, actions)
    for i, s in enumerate(states):
        np.testing.assert_allclose(frames[i], frame_observation(s, body_poses_from_state(s), _object(), actions[i]), atol=1e-14)


# ---- the residual policy's extra block ---------------------------------------------------------------

_NOMINAL = g1.NOMINAL_POSES["knees_bent"]


def _ramp(T: int, step: float = 0.001, start: float = 0.0) -> np.ndarray:
    """(T, 29) joints whose frame t sits ``start + t * step`` rad from nominal on every joint (the frame readable by eye)."""
    return _NOMINAL + (start + step * np.arange(T))[:, None] * np.ones(29)


def test_residual_extras_are_the_reference_joints_at_the_flow_offsets_held_at_the_end():
    from oc_drake.observation import RESIDUAL_BLOCK, RESIDUAL_EXTRAS_SIZE, residual_extras

    assert RESIDUAL_BLOCK == ("reference_joint_positions", 319) and RESIDUAL_EXTRAS_SIZE == 11 * 29
    offsets = [0, 1, 2, 3, 4, 8, 12, 16, 24, 32, 50]  # the paper's look-ahead, in ticks
    q = _ramp(100)
    for tick, frames in (
        (0, offsets),
        (60, [60, 61, 62, 63, 64, 68, 72, 76, 84, 92, 99]),  # 110 is past the end: the last frame, 99
        (99, [99] * 11),
        (250, [99] * 11),
        (-3, [0, 0, 0, 0, 1, 5, 9, 13, 21, 29, 47]),
    ):
        got = residual_extras(q, tick).reshape(11, 29)
        np.testing.assert_allclose(got, 0.001 * np.array(frames, dtype=float)[:, None] * np.ones(29), rtol=0, atol=1e-15)
    # The hold at the end is the flow's: the offset frames the flow reads are the ones read here.
    keyframes = [Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q[0])]
    keyframes.append(Keyframe(np.array([0.3, 0.0, 0.76]), yaw_quaternion(0.0), q[-1]))
    ref = build_reference(keyframes[0], [Phase("p", keyframes[1], (False, False, True, True))], object_names=())
    tick = ref.num_frames - 20
    p_WT, R_WT = ref.body_positions[tick, 0], ref.body_rotations[tick, 0]
    flow = sample_contact_flow(ref, tick, (p_WT, R_WT))
    extras = residual_extras(ref.joint_positions, tick).reshape(11, 29)
    for k, offset in enumerate(offsets):
        frame = min(tick + offset, ref.num_frames - 1)
        np.testing.assert_allclose(extras[k], ref.joint_positions[frame] - _NOMINAL, rtol=0, atol=1e-15)
        # the flow's frame at offset k is its frame at offset 0 sampled at that frame
        now = sample_contact_flow(ref, frame, (p_WT, R_WT))
        np.testing.assert_array_equal(flow.torso_position[k], now.torso_position[0])


def test_residual_extras_batch_each_env_with_its_own_length_and_tick():
    from oc_drake.observation import residual_extras

    lengths = [40, 100, 7]
    refs = [_ramp(n, start=i) for i, n in enumerate(lengths)]
    padded = np.stack([np.concatenate([r, np.repeat(r[-1:], 100 - len(r), axis=0)]) for r in refs])
    ticks = np.array([35, 10, 0])
    batched = residual_extras(padded, ticks, np.array(lengths))
    assert batched.shape == (3, 319)
    for i in range(3):
        np.testing.assert_array_equal(batched[i], residual_extras(refs[i], int(ticks[i])))
    np.testing.assert_array_equal(residual_extras(padded, 5)[1], residual_extras(refs[1], 5))  # one tick for every env


def test_residual_extras_refuse_malformed_input():
    from oc_drake.observation import residual_extras

    with pytest.raises(ValueError, match=r"joint_positions: expected shape \(T, 29\)"):
        residual_extras(np.zeros((10, 28)), 0)
    with pytest.raises(ValueError, match="one reference takes one tick"):
        residual_extras(np.zeros((10, 29)), np.array([0, 1]))
