"""PolicyMetadata: the JSON round trip, its validation, and the executor's check of a file's metadata."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.errors import InvalidPolicyError, OcDrakeError
from oc_drake.models import g1
from oc_drake.policy.metadata import FORMAT_VERSION, PolicyMetadata, check_matches, executor_metadata


def _distinct() -> PolicyMetadata:
    """Metadata whose every value differs from the executor's (and from each other's)."""
    rng = np.random.default_rng(7)
    return PolicyMetadata(
        joint_names=("hip", "knee", "ankle", "wrist"),
        default_pose=rng.normal(size=4),
        action_scale=rng.uniform(0.1, 0.9, size=4),
        action_mode="residual",
        observation_blocks=(("flow", 5), ("history[0].x", 2), ("extra", 1)),
        control_period_s=0.0125,
        kp=rng.uniform(10, 300, size=4),
        kd=rng.uniform(0, 10, size=4),
        input_name="obs_in",
        input_size=8,
        output_name="act_out",
        output_size=4,
    )


def test_the_json_round_trip_keeps_every_value_exactly():
    rng = np.random.default_rng(7)  # the same draws as _distinct, as an independent record of the inputs
    pose, scale, kp, kd = (
        rng.normal(size=4),
        rng.uniform(0.1, 0.9, size=4),
        rng.uniform(10, 300, size=4),
        rng.uniform(0, 10, size=4),
    )
    text = _distinct().to_json()
    raw = json.loads(text)
    assert raw["format_version"] == FORMAT_VERSION and raw["action_mode"] == "residual"
    back = PolicyMetadata.from_json(text)
    assert back.joint_names == ("hip", "knee", "ankle", "wrist")
    assert back.observation_blocks == (("flow", 5), ("history[0].x", 2), ("extra", 1))
    assert back.action_mode == "residual" and back.control_period_s == 0.0125
    assert (back.input_name, back.input_size, back.output_name, back.output_size) == ("obs_in", 8, "act_out", 4)
    for name, expected in (("default_pose", pose), ("action_scale", scale), ("kp", kp), ("kd", kd)):
        np.testing.assert_array_equal(getattr(back, name), expected)  # exact: JSON writes floats by repr
        assert getattr(back, name).dtype == np.float64 and not getattr(back, name).flags.writeable


def test_the_executor_metadata_is_the_g1_and_the_observation_layout():
    m = executor_metadata()
    assert m.joint_names == g1.JOINT_NAMES and len(m.joint_names) == 29
    assert m.input_size == 1229 and sum(size for _, size in m.observation_blocks) == 1229
    assert m.observation_blocks[0] == ("contact_flow[0].torso_position", 3)
    assert m.observation_blocks[-1] == ("history[4].object_corners", 24)
    flow = [size for name, size in m.observation_blocks if name.startswith("contact_flow[")]
    assert sum(flow) == FLOW_SIZE == 539 and len(m.observation_blocks) == 11 * 11 + 5 * 9
    assert m.control_period_s == 0.02 and m.action_mode == "absolute" and m.output_size == 29
    np.testing.assert_array_equal(m.kp, g1.KP)
    np.testing.assert_array_equal(m.kd, g1.KD)
    np.testing.assert_array_equal(m.action_scale, g1.ACTION_SCALE)
    np.testing.assert_array_equal(m.default_pose, g1.NOMINAL_POSES["knees_bent"])
    check_matches(PolicyMetadata.from_json(m.to_json()), m)  # its own file is accepted


def test_the_residual_executor_metadata_adds_the_reference_joints_after_the_policy_observation():
    absolute, residual = executor_metadata(), executor_metadata("residual")
    assert residual.action_mode == "residual" and residual.input_size == 1229 + 319 == 1548
    assert residual.observation_blocks[:-1] == absolute.observation_blocks
    assert residual.observation_blocks[-1] == ("residual.reference_joint_positions", 11 * 29)
    for name in ("joint_names", "control_period_s", "input_name", "output_name", "output_size"):
        assert getattr(residual, name) == getattr(absolute, name)
    for name in ("default_pose", "action_scale", "kp", "kd"):
        np.testing.assert_array_equal(getattr(residual, name), getattr(absolute, name))
    check_matches(PolicyMetadata.from_json(residual.to_json()), residual)
    # Each layout refuses the other mode for its mode, before any size differs.
    for found, expected, names in (
        (residual, absolute, ("'absolute'", "'residual'")),
        (absolute, residual, ("'residual'", "'absolute'")),
    ):
        with pytest.raises(InvalidPolicyError, match=rf"^metadata\.action_mode: expected {names[0]}, found {names[1]}$"):
            check_matches(found, expected)
    with pytest.raises(
        InvalidPolicyError, match=r"^metadata\.action_mode: expected one of 'absolute', 'residual', 'balanced', found 'delta'$"
    ):
        executor_metadata("delta")


def _swap(names: tuple, i: int, j: int) -> tuple:
    out = list(names)
    out[i], out[j] = out[j], out[i]
    return tuple(out)


def _bump(values: np.ndarray, j: int, by: float) -> np.ndarray:
    out = np.array(values)
    out[j] += by
    return out


_E = executor_metadata()
_BLOCKS_GROWN = (*_E.observation_blocks[:-1], (_E.observation_blocks[-1][0], 25))

MISMATCHES = [
    # (the changed fields, the field named, the expected then the found value as the message shows them)
    ({"joint_names": _swap(_E.joint_names, 3, 9)}, "metadata.joint_names[3]", repr(_E.joint_names[3]), repr(_E.joint_names[9])),
    (
        {"default_pose": _bump(_E.default_pose, 5, 0.1)},
        "metadata.default_pose[5]",
        repr(_E.default_pose[5].item()),
        repr(_E.default_pose[5].item() + 0.1),
    ),
    (
        {"action_scale": _bump(_E.action_scale, 0, 0.5)},
        "metadata.action_scale[0]",
        repr(_E.action_scale[0].item()),
        repr(_E.action_scale[0].item() + 0.5),
    ),
    ({"kp": _bump(_E.kp, 28, 1.0)}, "metadata.kp[28]", repr(_E.kp[28].item()), repr(_E.kp[28].item() + 1.0)),
    ({"kd": _bump(_E.kd, 12, 2.0)}, "metadata.kd[12]", repr(_E.kd[12].item()), repr(_E.kd[12].item() + 2.0)),
    ({"action_mode": "residual"}, "metadata.action_mode", "'absolute'", "'residual'"),
    ({"control_period_s": 0.01}, "metadata.control_period_s", "0.02", "0.01"),
    (
        {"observation_blocks": _swap(_E.observation_blocks, 1, 2)},
        "metadata.observation_blocks[1]",
        "('contact_flow[0].torso_rotation', 6)",
        "('contact_flow[0].left_hand_position', 3)",
    ),
    ({"observation_blocks": _BLOCKS_GROWN, "input_size": 1230}, "metadata.input_size", "1229", "1230"),
    ({"input_name": "obs"}, "metadata.input_name", "'observation'", "'obs'"),
    ({"output_name": "act"}, "metadata.output_name", "'action'", "'act'"),
]


@pytest.mark.parametrize(("changes", "field", "expected", "found"), MISMATCHES, ids=[m[1] for m in MISMATCHES])
def test_each_mismatch_is_refused_naming_the_field_and_both_values(changes, field, expected, found):
    wrong = PolicyMetadata.from_json(dataclasses.replace(_E, **changes).to_json())
    with pytest.raises(InvalidPolicyError) as info:
        check_matches(wrong, _E)
    e = info.value
    assert isinstance(e, OcDrakeError) and e.field == field
    assert str(e).startswith(f"{field}: expected {expected}, found {found}"), str(e)
    assert "\n" not in str(e)


def test_fewer_joints_are_refused_by_their_count_and_an_unknown_joint_by_its_name():
    fewer = dataclasses.replace(
        _E,
        joint_names=_E.joint_names[:-1],
        default_pose=_E.default_pose[:-1],
        action_scale=_E.action_scale[:-1],
        kp=_E.kp[:-1],
        kd=_E.kd[:-1],
        output_size=28,
    )
    with pytest.raises(InvalidPolicyError, match=r"^metadata\.output_size: expected 29, found 28$"):
        check_matches(fewer, _E)
    renamed = dataclasses.replace(_E, joint_names=(*_E.joint_names[:-1], "extra_joint"))
    with pytest.raises(
        InvalidPolicyError, match=r"^metadata\.joint_names\[28\]: expected 'right_wrist_yaw_joint', found 'extra_joint'$"
    ):
        check_matches(renamed, _E)


def _json_with(**changes) -> str:
    raw = json.loads(_E.to_json())
    for key, value in changes.items():
        if value is _DROP:
            del raw[key]
        else:
            raw[key] = value
    return json.dumps(raw)


_DROP = object()

INVALID = [
    # (JSON text, the field named, a part of the reason)
    ("not json {", "metadata", "not JSON"),
    ("[1, 2]", "metadata", "expected a JSON object, found list"),
    (_json_with(format_version=2), "metadata.format_version", "expected 1, found 2"),
    (_json_with(format_version=_DROP), "metadata.format_version", "missing"),
    (_json_with(format_version=True), "metadata.format_version", "expected 1, found True"),
    (_json_with(kp=_DROP), "metadata.kp", "missing"),
    (_json_with(surprise=1), "metadata.surprise", "unknown field"),
    (_E.to_json().replace('"control_period_s": 0.02', '"control_period_s": NaN'), "metadata", "not JSON"),
    (_json_with(control_period_s=-0.02), "metadata.control_period_s", "expected a positive number of seconds, found -0.02"),
    (_json_with(control_period_s="0.02"), "metadata.control_period_s", "found '0.02'"),
    (_json_with(kp=[1.0] * 28), "metadata.kp", "expected shape (29,), one per joint, found (28,)"),
    (_json_with(kd=["a"] * 29), "metadata.kd", "expected a list of numbers"),
    (_json_with(kp=[0.0] * 29), "metadata.kp", "expected positive values"),
    (
        _json_with(action_mode="torque"),
        "metadata.action_mode",
        "expected one of 'absolute', 'residual', 'balanced', found 'torque'",
    ),
    (_json_with(joint_names=["a"] * 29), "metadata.joint_names", "expected distinct names, found ['a'] more than once"),
    (_json_with(joint_names="abc"), "metadata.joint_names", "expected a list of joint names"),
    (_json_with(observation_blocks=[["a", 1229.0]]), "metadata.observation_blocks[0]", "expected [name, positive size]"),
    (
        _json_with(observation_blocks=[["a", 1000]]),
        "metadata.observation_blocks",
        "expected sizes summing to input_size 1229, found 1000",
    ),
    (_json_with(output_size=28), "metadata.output_size", "expected 29 (one action per joint), found 28"),
    (_json_with(output_name="observation"), "metadata.output_name", "expected a name other than the input's"),
    (_json_with(input_size=0), "metadata.input_size", "expected a positive whole number, found 0"),
]


@pytest.mark.parametrize(("text", "field", "reason"), INVALID, ids=[f"{i}-{m[1]}" for i, m in enumerate(INVALID)])
def test_invalid_metadata_is_refused_naming_the_field(text, field, reason):
    with pytest.raises(InvalidPolicyError) as info:
        PolicyMetadata.from_json(text)
    assert info.value.field == field, str(info.value)
    assert reason in info.value.reason and "\n" not in str(info.value), str(info.value)


def test_a_huge_value_found_in_a_file_is_shown_cut_to_one_short_line():
    text = _json_with(action_mode="x" * 10_000 + "\nsecond line")
    with pytest.raises(InvalidPolicyError) as info:
        PolicyMetadata.from_json(text)
    assert len(str(info.value)) < 200 and "\n" not in str(info.value)
