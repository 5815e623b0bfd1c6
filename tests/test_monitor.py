"""The failure monitor's core: deviation, config validation, watched frames, debounce."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from oc_drake.models import g1
from oc_drake.monitor import (
    MonitorConfig,
    MonitorState,
    first_watched_frame,
    monitor_step,
    object_deviation,
    watched_frames,
)
from oc_drake.reference import Keyframe, Phase, TimeScaling, build_reference, hold_reference
from oc_drake.spatial import quat_multiply, rotation_to_quat, rpy_to_rotation, yaw_quaternion

Q0 = g1.NOMINAL_POSES["knees_bent"]
STAND = (False, False, True, True)
HOLD = (True, True, True, True)
BOX = np.array([0.6, 0.0, 0.4])


def _pose(p, yaw: float = 0.0) -> np.ndarray:
    return np.concatenate([np.asarray(p, dtype=np.float64), yaw_quaternion(yaw)])


def _kf(x: float = 0.0, box=BOX, box_yaw: float = 0.0, dq: float = 0.0) -> Keyframe:
    return Keyframe(np.array([x, 0.0, 0.757]), yaw_quaternion(0.0), Q0 + dq, _pose(box, box_yaw)[None])


def _hold_then_lift(lift_contacts=HOLD):
    """Approach (box still, hands off) for 0.2 s, then lift the box 0.2 m with ``lift_contacts``."""
    start = _kf()
    near = _kf(x=0.1, dq=0.05)
    lifted = _kf(x=0.1, box=BOX + [0.0, 0.0, 0.2], dq=0.05)
    ref = build_reference(
        start,
        [Phase("approach", near, STAND, duration_s=0.2), Phase("lift", lifted, lift_contacts)],
        object_names=("box",),
    )
    return ref, int(np.sum(ref.phase == ref.phase_names.index("approach")))


def _held_ref(ticks: int = 40):
    return hold_reference(_kf(), ticks, contacts=HOLD, object_names=("box",))


# --- deviation -------------------------------------------------------------------------------------------------------------


def test_pure_translation_is_the_euclidean_distance():
    obs, pred = _pose([1.0, 2.0, 0.5], 0.3), _pose([1.3, 2.4, 0.5], 0.3)
    assert object_deviation(obs, pred, 0.25) == pytest.approx(0.5, abs=1e-12)
    assert object_deviation(obs, pred, 0.0) == pytest.approx(0.5, abs=1e-12)
    # the yaw weight does not touch a pure translation; a vertical offset counts the same
    assert object_deviation(_pose([0, 0, 0.3]), _pose([0, 0, 0]), 10.0) == pytest.approx(0.3, abs=1e-12)


def test_pure_yaw_is_weighted_and_wraps_at_pi():
    p = [0.5, 0.0, 0.4]
    assert object_deviation(_pose(p, 0.4), _pose(p, 0.1), 0.25) == pytest.approx(0.25 * 0.3, abs=1e-12)
    assert object_deviation(_pose(p, 0.1), _pose(p, 0.4), 2.0) == pytest.approx(2.0 * 0.3, abs=1e-12)
    # 3.0 and -3.0 rad are 2 pi - 6 = 0.283 rad apart, not 6 rad
    assert object_deviation(_pose(p, 3.0), _pose(p, -3.0), 1.0) == pytest.approx(2 * np.pi - 6.0, abs=1e-12)
    assert object_deviation(_pose(p, -3.1), _pose(p, 3.1), 1.0) == pytest.approx(2 * np.pi - 6.2, abs=1e-12)
    # a half turn is the largest yaw error
    assert object_deviation(_pose(p, np.pi / 2), _pose(p, -np.pi / 2), 1.0) == pytest.approx(np.pi, abs=1e-12)
    # q and -q are the same orientation
    neg = _pose(p, 0.7)
    neg[3:] *= -1
    assert object_deviation(neg, _pose(p, 0.7), 1.0) == pytest.approx(0.0, abs=1e-12)


def test_a_tilt_does_not_count_and_a_box_on_its_side_reads_steady():
    from oc_drake.spatial import axis_angle_to_rotation, quat_to_rotation, yaw_of_quat

    p = [0.5, 0.0, 0.4]
    rng = np.random.default_rng(4)
    for _ in range(20):
        # A tilt about any horizontal axis, by up to 80 degrees, of a box at any heading: no yaw error.
        heading = rng.uniform(-np.pi, np.pi)
        axis = np.array([*rng.normal(size=2), 0.0])
        tilt = axis_angle_to_rotation(axis / np.linalg.norm(axis), rng.uniform(-1.4, 1.4))
        tilted = np.concatenate([p, rotation_to_quat(tilt @ quat_to_rotation(yaw_quaternion(heading)))])
        assert object_deviation(tilted, _pose(p, heading), 1.0) == pytest.approx(0.0, abs=1e-12)
    # Roll and pitch together (rpy 0.4, -0.3) turn the box about z a little: second order, 0.06 rad here.
    rolled = np.concatenate([p, rotation_to_quat(rpy_to_rotation([0.4, -0.3, 0.2]))])
    assert 0.0 < float(object_deviation(rolled, _pose(p, 0.2), 1.0)) < 0.07
    # A box lying on its side with its x axis straight up, wobbling by a milliradian against the pose it was
    # planned from (carry-box eval seed 917 episode 10): the heading of its x axis swings by radians, the
    # deviation stays at the wobble.
    side = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), -np.pi / 2))
    planned = np.concatenate([p, side])
    for a in rng.normal(size=(20, 3)):
        wobble = rotation_to_quat(axis_angle_to_rotation(a / np.linalg.norm(a), 1e-3) @ quat_to_rotation(side))
        assert float(object_deviation(np.concatenate([p, wobble]), planned, 1.0)) < 2e-3
    wobbles = [
        rotation_to_quat(axis_angle_to_rotation(a / np.linalg.norm(a), 1e-3) @ quat_to_rotation(side))
        for a in rng.normal(size=(20, 3))
    ]
    assert np.ptp(yaw_of_quat(np.array(wobbles))) > 1.0  # what the old definition read


def _turn_about_z(q_obs: np.ndarray, q_pred: np.ndarray) -> float:
    """Independently: the angle of the rotation R_obs R_pred^T's twist about z (swing-twist, by matrices)."""
    from oc_drake.spatial import quat_to_rotation

    R = quat_to_rotation(q_obs) @ quat_to_rotation(q_pred).T
    # The twist angle t minimises the swing: the turn about z whose rotation is nearest R, maximising trace(Rz(t)^T R).
    return float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))


def test_deviation_is_batched_and_broadcasts():
    rng = np.random.default_rng(0)
    obs = np.concatenate([rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3, 4))], axis=-1)
    obs[..., 3:] /= np.linalg.norm(obs[..., 3:], axis=-1, keepdims=True)
    pred = np.concatenate([rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3, 4))], axis=-1)
    pred[..., 3:] /= np.linalg.norm(pred[..., 3:], axis=-1, keepdims=True)
    d = object_deviation(obs, pred, 0.25)
    assert d.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            assert d[i, j] == pytest.approx(float(object_deviation(obs[i, j], pred[i, j], 0.25)), abs=1e-12)
            # the scalar against an independent computation of the turn about z between the two orientations
            dyaw = _turn_about_z(obs[i, j, 3:], pred[i, j, 3:])
            expected = np.linalg.norm(obs[i, j, :3] - pred[i, j, :3]) + 0.25 * abs(dyaw)
            assert d[i, j] == pytest.approx(expected, abs=1e-9)
    np.testing.assert_allclose(object_deviation(obs, pred[0], 0.25), [object_deviation(o, pred[0], 0.25) for o in obs])


def test_deviation_rejects_a_bad_pose_shape():
    with pytest.raises(ValueError, match="observed, predicted"):
        object_deviation(np.zeros(6), np.zeros(7), 0.25)


# --- config ----------------------------------------------------------------------------------------------------------------


def test_default_config_is_valid():
    c = MonitorConfig()
    assert c.validate() is c
    assert (c.threshold, c.yaw_weight, c.debounce_ticks, c.watch) == (0.15, 0.25, 3, "contact")
    MonitorConfig(threshold=np.float64(0.1), yaw_weight=0, debounce_ticks=np.int64(1), watch="always").validate()


@pytest.mark.parametrize(
    ("kwargs", "field", "shown"),
    [
        ({"threshold": 0.0}, "threshold", "0.0"),
        ({"threshold": -0.1}, "threshold", "-0.1"),
        ({"threshold": float("nan")}, "threshold", "nan"),
        ({"yaw_weight": -0.01}, "yaw_weight", "-0.01"),
        ({"debounce_ticks": 0}, "debounce_ticks", "0"),
        ({"debounce_ticks": 2.0}, "debounce_ticks", "2.0"),
        ({"watch": "sometimes"}, "watch", "'sometimes'"),
    ],
)
def test_invalid_config_names_the_field_and_value(kwargs, field, shown):
    with pytest.raises(ValueError, match=rf"MonitorConfig\.{field}: .*got {shown}"):
        MonitorConfig(**kwargs).validate()
    with pytest.raises(ValueError, match=rf"MonitorConfig\.{field}"):
        monitor_step(MonitorConfig(**kwargs), MonitorState(), _held_ref(), 0, np.array([_pose(BOX)]))


# --- watched frames --------------------------------------------------------------------------------------------------------


def test_hold_then_lift_is_watched_from_the_grasp_to_the_end():
    ref, approach = _hold_then_lift()
    T = ref.num_frames
    assert 11 <= approach < T - 5  # frame 0 and at least the 10 ticks of 0.2 s
    watched = watched_frames(ref, "contact")
    assert watched.shape == (T,) and watched.dtype == bool
    np.testing.assert_array_equal(watched, np.arange(T) >= approach)
    assert first_watched_frame(ref) == approach
    np.testing.assert_array_equal(watched_frames(ref, "always"), np.ones(T, dtype=bool))


def test_motion_alone_starts_the_watch_for_foot_skills():
    # a push with the hands flagged off (a kick or slide): only the predicted motion tells
    ref, approach = _hold_then_lift(lift_contacts=STAND)
    z = ref.object_poses[:, 0, 2]
    first = int(np.flatnonzero(np.abs(z - z[0]) > 1e-3)[0])
    assert first >= approach and z[first - 1] - z[0] <= 1e-3
    np.testing.assert_array_equal(watched_frames(ref), np.arange(ref.num_frames) >= first)


def test_a_turn_in_place_starts_the_watch():
    start = _kf()
    turned = _kf(box_yaw=0.5)
    ref = build_reference(
        start, [Phase("turn", turned, STAND, duration_s=0.5)], object_names=("box",), scaling=TimeScaling.LINEAR
    )
    # linear: 0.5 rad over 25 ticks, 0.02 rad a tick; frame 1 already exceeds 1e-3 rad
    np.testing.assert_array_equal(watched_frames(ref), np.arange(ref.num_frames) >= 1)


def test_a_plan_that_never_touches_or_moves_an_object_watches_nothing():
    ref = hold_reference(_kf(), 20, contacts=STAND, object_names=("box",))
    assert first_watched_frame(ref) is None
    assert not watched_frames(ref).any()
    with pytest.raises(ValueError, match="watch"):
        watched_frames(ref, "sometimes")  # type: ignore[arg-type]


# --- monitor_step ----------------------------------------------------------------------------------------------------------


def _run(config, ref, frames, observed):
    state, states = MonitorState(), []
    for k, obs in zip(frames, observed, strict=True):
        state = monitor_step(config, state, ref, k, obs)
        states.append(state)
    return states


def test_exactly_debounce_ticks_trigger():
    ref = _held_ref()
    off = np.array([_pose(BOX + [0.2, 0.0, 0.0])])  # 0.2 m > 0.15
    for n in (1, 3, 5):
        states = _run(MonitorConfig(debounce_ticks=n), ref, range(n + 2), [off] * (n + 2))
        assert [s.request for s in states] == [False] * (n - 1) + [True] * 3
        assert [s.consecutive_ticks for s in states] == list(range(1, n + 3))
        assert all(s.deviation == pytest.approx(0.2, abs=1e-12) for s in states)


def test_an_interruption_restarts_the_count():
    ref = _held_ref()
    on, off = np.array([_pose(BOX)]), np.array([_pose(BOX + [0.0, 0.16, 0.0])])
    seq = [off, off, on, off, off, off, on]
    states = _run(MonitorConfig(), ref, range(len(seq)), seq)
    assert [s.consecutive_ticks for s in states] == [1, 2, 0, 1, 2, 3, 0]
    assert [s.request for s in states] == [False, False, False, False, False, True, False]


def test_threshold_is_strict_and_yaw_counts():
    ref = _held_ref()
    # 0.10 m plus 0.25 m/rad * 0.2 rad = 0.15: not over 0.15 (strictly greater is a failure tick)
    at = np.array([_pose(BOX + [0.1, 0.0, 0.0], 0.2)])
    assert monitor_step(MonitorConfig(), MonitorState(), ref, 0, at).deviation == pytest.approx(0.15, abs=1e-12)
    over = np.array([_pose(BOX + [0.1, 0.0, 0.0], 0.21)])
    assert monitor_step(MonitorConfig(debounce_ticks=1), MonitorState(), ref, 0, over).request
    assert not monitor_step(MonitorConfig(debounce_ticks=1, yaw_weight=0.0), MonitorState(), ref, 0, over).request


def test_no_request_before_the_watched_region():
    ref, approach = _hold_then_lift()
    # the box is 0.5 m from its plan all along (it was never where the plan thought)
    off = np.array([_pose(BOX + [0.5, 0.0, 0.0])])
    states = _run(MonitorConfig(), ref, range(approach + 3), [off] * (approach + 3))
    assert not any(s.request for s in states[:approach])
    assert all(s.consecutive_ticks == 0 for s in states[:approach])
    assert all(s.deviation == pytest.approx(0.5, abs=1e-12) for s in states[:approach])  # reported, not counted
    assert [s.request for s in states[approach:]] == [False, False, True]
    # watching always, the same run requests on its third tick
    always = _run(MonitorConfig(watch="always"), ref, range(approach), [off] * approach)
    assert [s.request for s in always[:3]] == [False, False, True]


def test_frames_outside_the_reference_are_clamped():
    ref, _ = _hold_then_lift()
    T = ref.num_frames
    last, first = ref.object_poses[-1], ref.object_poses[0]
    cfg = MonitorConfig(debounce_ticks=1)
    assert monitor_step(cfg, MonitorState(), ref, T + 100, last).deviation == pytest.approx(0.0, abs=1e-12)
    past = monitor_step(cfg, MonitorState(), ref, T + 100, first)
    assert past.deviation == pytest.approx(0.2, abs=1e-12) and past.request  # a placed box stays watched
    before = monitor_step(cfg, MonitorState(), ref, -5, first)
    assert before.deviation == pytest.approx(0.0, abs=1e-12) and not before.request


def test_deviation_is_the_worst_object():
    start = Keyframe(np.array([0.0, 0.0, 0.757]), yaw_quaternion(0.0), Q0, np.array([_pose(BOX), _pose([0.0, 1.0, 0.3])]))
    ref = hold_reference(start, 10, contacts=HOLD, object_names=("box", "crate"))
    observed = np.array([_pose(BOX + [0.01, 0, 0]), _pose([0.0, 1.3, 0.3])])
    s = monitor_step(MonitorConfig(debounce_ticks=1), MonitorState(), ref, 2, observed)
    assert s.deviation == pytest.approx(0.3, abs=1e-12) and s.request
    with pytest.raises(ValueError, match=r"observed_poses: expected shape \(2, 7\)"):
        monitor_step(MonitorConfig(), MonitorState(), ref, 2, observed[:1])


def test_a_plan_without_objects_never_requests():
    ref = hold_reference(Keyframe(np.array([0.0, 0.0, 0.757]), yaw_quaternion(0.0), Q0), 10, contacts=HOLD)
    assert ref.object_poses.shape == (10, 0, 7)
    for watch in ("contact", "always"):
        states = _run(MonitorConfig(debounce_ticks=1, watch=watch), ref, range(10), [np.zeros((0, 7))] * 10)
        assert all(s == MonitorState(0, 0.0, False) for s in states)


def test_monitor_is_a_pure_core():
    code = "import sys, oc_drake.monitor\nprint(','.join(m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules))\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == ""


def test_a_turn_just_over_the_tolerance_starts_the_watch():
    # frame 1 turned 5e-4 rad (under the 1e-3 rad tolerance), frame 2 turned 2e-3 rad (over it)
    q0 = yaw_quaternion(0.3)
    ref = hold_reference(_kf(), 4, contacts=STAND, object_names=("box",))
    poses = ref.object_poses.copy()
    poses[:, 0, 3:] = q0
    poses[1, 0, 3:] = quat_multiply(q0, yaw_quaternion(5e-4))
    poses[2:, 0, 3:] = quat_multiply(q0, rotation_to_quat(rpy_to_rotation([2e-3, 0.0, 0.0])))  # a tilt counts too
    assert first_watched_frame(replace(ref, object_poses=poses)) == 2


def test_a_headless_objects_orientation_is_not_compared():
    # A ball kicked in Drake's point contact spins about z where it lies: a yaw error of a sphere is no error.
    start = Keyframe(np.array([0.0, 0.0, 0.757]), yaw_quaternion(0.0), Q0, np.array([_pose(BOX), _pose([0.0, 1.0, 0.1])]))
    ref = hold_reference(start, 10, contacts=HOLD, object_names=("box", "ball"))
    spun = np.array([_pose(BOX), _pose([0.0, 1.0, 0.1], 2.0)])
    cfg = MonitorConfig(debounce_ticks=1)
    assert monitor_step(cfg, MonitorState(), ref, 2, spun).deviation == pytest.approx(0.5, abs=1e-12)
    headless = replace(cfg, headless=("ball",))
    assert monitor_step(headless, MonitorState(), ref, 2, spun).deviation == pytest.approx(0.0, abs=1e-12)
    turned_box = np.array([_pose(BOX, 2.0), _pose([0.0, 1.0, 0.1])])  # the box's heading still counts
    assert monitor_step(headless, MonitorState(), ref, 2, turned_box).deviation == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(headless.yaw_weights(("box", "ball")), [0.25, 0.0])
    with pytest.raises(ValueError, match="MonitorConfig.headless"):
        MonitorConfig(headless=["ball"]).validate()  # type: ignore[arg-type]
