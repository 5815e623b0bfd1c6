"""What a policy file says about itself: the contract between an exported actor and the executor that runs it.

A policy file (`oc_drake.policy.onnx_policy`) carries one JSON object under the ONNX model's
``metadata_props`` key `METADATA_KEY`: the format version, the joint order, the action mapping
(mode, default pose, scale), the PD gains it was trained with, the control period, the observation
layout (block names and sizes) and the names and sizes of the graph's input and output.
`executor_metadata` is what the Drake policy executor runs, in either action mode (a ``residual``
policy's observation has one more block, `RESIDUAL_OBSERVATION_BLOCK`); `check_matches` compares a
file's metadata with it field by field. Pure: json and numpy only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.actions import ACTION_MODES, uses_reference
from oc_drake.errors import InvalidPolicyError
from oc_drake.models import g1
from oc_drake.observation import RESIDUAL_BLOCK, ObservationSpec
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]

METADATA_KEY = "oc_drake.policy"
"""The ``metadata_props`` key of the policy metadata in an ONNX policy file."""
FORMAT_VERSION = 1
"""The policy file format this code reads and writes."""
MAX_METADATA_CHARS = 1_000_000
"""Longest metadata JSON accepted (the executor's is about 10,000 characters)."""

RESIDUAL_OBSERVATION_BLOCK: tuple[str, int] = (f"residual.{RESIDUAL_BLOCK[0]}", RESIDUAL_BLOCK[1])
"""The block a ``residual`` policy reads after the 1229 of the policy observation (`oc_drake.observation.residual_extras`)."""

_PER_JOINT = ("default_pose", "action_scale", "kp", "kd")
_RTOL, _ATOL = 1e-9, 1e-12
"""Per-joint arrays match to a relative 1e-9 (and 1e-12 absolute, for zeros)."""


def _show(value: Any, limit: int = 80) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (values found in a file can be anything)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bad(field: str, reason: str) -> InvalidPolicyError:
    return InvalidPolicyError(reason, field=f"metadata.{field}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _per_joint(field: str, value: ArrayLike, joints: int) -> FloatArray:
    """``value`` as a read-only finite float64 (joints,) array; `InvalidPolicyError` naming ``field`` otherwise."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _bad(field, f"expected {joints} numbers, found {_show(value)}") from None
    if a.shape != (joints,):
        raise _bad(field, f"expected shape ({joints},), one per joint, found {a.shape}")
    if not np.all(np.isfinite(a)):
        raise _bad(field, f"expected finite numbers, found {_show(a.tolist())}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PolicyMetadata:
    """The metadata of a policy file; the constructor validates it (`InvalidPolicyError` naming the field).

    Attributes:
        joint_names: the joints, in the order of the action and of every per-joint field.
        default_pose: (J,) joint positions an ``absolute`` action is an offset from, rad.
        action_scale: (J,) joint offset per unit action, rad.
        action_mode: ``absolute`` or ``residual`` (`oc_drake.actions`).
        observation_blocks: (name, size) of every block of the input vector, in order; the sizes sum
            to ``input_size``.
        control_period_s: the policy's tick, s.
        kp: (J,) joint PD stiffness, N m/rad.
        kd: (J,) joint PD damping, N m s/rad.
        input_name: the graph's input (float32, shape (batch, ``input_size``)).
        input_size: the observation length.
        output_name: the graph's output (float32, shape (batch, ``output_size``)).
        output_size: the action length (J).
        format_version: the file format (`FORMAT_VERSION`, the only one this code knows).
    """

    joint_names: tuple[str, ...]
    default_pose: FloatArray
    action_scale: FloatArray
    action_mode: str
    observation_blocks: tuple[tuple[str, int], ...]
    control_period_s: float
    kp: FloatArray
    kd: FloatArray
    input_name: str
    input_size: int
    output_name: str
    output_size: int
    format_version: int = FORMAT_VERSION

    def __post_init__(self) -> None:
        if not _is_int(self.format_version) or self.format_version != FORMAT_VERSION:
            raise _bad("format_version", f"expected {FORMAT_VERSION}, found {_show(self.format_version)}")
        names = tuple(self.joint_names) if isinstance(self.joint_names, list | tuple) else None
        if not names or not all(isinstance(n, str) and n for n in names):
            raise _bad("joint_names", f"expected a list of joint names, found {_show(self.joint_names)}")
        if len(set(names)) != len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise _bad("joint_names", f"expected distinct names, found {_show(twice)} more than once")
        object.__setattr__(self, "joint_names", names)
        for name in _PER_JOINT:
            object.__setattr__(self, name, _per_joint(name, getattr(self, name), len(names)))
        if np.any(self.action_scale <= 0):
            raise _bad("action_scale", f"expected positive values, found {_show(self.action_scale.tolist())}")
        if np.any(self.kp <= 0):
            raise _bad("kp", f"expected positive values, found {_show(self.kp.tolist())}")
        if np.any(self.kd < 0):
            raise _bad("kd", f"expected values >= 0, found {_show(self.kd.tolist())}")
        if self.action_mode not in ACTION_MODES:
            raise _bad("action_mode", f"expected one of {', '.join(map(repr, ACTION_MODES))}, found {_show(self.action_mode)}")
        if not _is_number(self.control_period_s) or not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise _bad("control_period_s", f"expected a positive number of seconds, found {_show(self.control_period_s)}")
        object.__setattr__(self, "control_period_s", float(self.control_period_s))
        for name in ("input_name", "output_name"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise _bad(name, f"expected a name, found {_show(getattr(self, name))}")
        if self.input_name == self.output_name:
            raise _bad("output_name", f"expected a name other than the input's, found {_show(self.output_name)}")
        for name in ("input_size", "output_size"):
            if not _is_int(getattr(self, name)) or getattr(self, name) <= 0:
                raise _bad(name, f"expected a positive whole number, found {_show(getattr(self, name))}")
        if self.output_size != len(names):
            raise _bad("output_size", f"expected {len(names)} (one action per joint), found {self.output_size}")
        object.__setattr__(self, "observation_blocks", self._checked_blocks())

    def _checked_blocks(self) -> tuple[tuple[str, int], ...]:
        raw = self.observation_blocks
        if not isinstance(raw, list | tuple) or not raw:
            raise _bad("observation_blocks", f"expected a list of [name, size] pairs, found {_show(raw)}")
        blocks: list[tuple[str, int]] = []
        for i, block in enumerate(raw):
            if not (
                isinstance(block, list | tuple)
                and len(block) == 2
                and isinstance(block[0], str)
                and block[0]
                and _is_int(block[1])
                and block[1] > 0
            ):
                raise _bad(f"observation_blocks[{i}]", f"expected [name, positive size], found {_show(block)}")
            blocks.append((block[0], block[1]))
        if len({name for name, _ in blocks}) != len(blocks):
            raise _bad("observation_blocks", "expected distinct block names, found a name more than once")
        total = sum(size for _, size in blocks)
        if total != self.input_size:
            raise _bad("observation_blocks", f"expected sizes summing to input_size {self.input_size}, found {total}")
        return tuple(blocks)

    def to_json(self) -> str:
        """The metadata as one JSON object (floats written exactly, so `from_json` gives the same values)."""
        out: dict[str, Any] = {"format_version": self.format_version}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _PER_JOINT:
                value = [float(v) for v in value]
            elif f.name == "joint_names":
                value = list(value)
            elif f.name == "observation_blocks":
                value = [[name, size] for name, size in value]
            out[f.name] = value
        return json.dumps(out, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> PolicyMetadata:
        """Parse and validate metadata JSON; `InvalidPolicyError` naming the field for anything wrong.

        The format version is checked first (a later format may lay out the rest differently); then
        every field must be there, and no other.
        """
        if not isinstance(text, str):
            raise InvalidPolicyError(f"expected JSON text, found {type(text).__name__}", field="metadata")
        if len(text) > MAX_METADATA_CHARS:
            raise InvalidPolicyError(f"{len(text)} characters, at most {MAX_METADATA_CHARS} expected", field="metadata")

        def no_constants(name: str) -> float:
            raise ValueError(f"{name} is not a number")

        try:
            raw = json.loads(text, parse_constant=no_constants)
        except (ValueError, RecursionError) as e:
            raise InvalidPolicyError(f"not JSON ({_show(str(e))})", field="metadata") from None
        if not isinstance(raw, dict):
            raise InvalidPolicyError(f"expected a JSON object, found {type(raw).__name__}", field="metadata")
        if "format_version" not in raw:
            raise _bad("format_version", f"missing (expected {FORMAT_VERSION})")
        if not _is_int(raw["format_version"]) or raw["format_version"] != FORMAT_VERSION:
            raise _bad("format_version", f"expected {FORMAT_VERSION}, found {_show(raw['format_version'])}")
        known = [f.name for f in fields(cls)]
        for name in known:
            if name not in raw:
                raise _bad(name, "missing")
        for name in raw:
            if name not in known:
                raise _bad(str(name), "unknown field")
        for name in _PER_JOINT:
            value = raw[name]
            if not isinstance(value, list) or not all(_is_number(v) for v in value):
                raise _bad(name, f"expected a list of numbers, found {_show(value)}")
        return cls(**{name: raw[name] for name in known})


def executor_metadata(action_mode: str = "absolute") -> PolicyMetadata:
    """The metadata the Drake policy executor runs in ``action_mode``: the G1's canonical joints, its gains, 50 Hz.

    The observation is `ObservationSpec`'s policy blocks (1229); ``residual`` adds
    `RESIDUAL_OBSERVATION_BLOCK` (319, 1548 in all), and so does ``balanced``. Actions are scaled by `g1.ACTION_SCALE`:
    ``absolute`` around ``g1.NOMINAL_POSES[g1.DEFAULT_POSE]``, ``residual`` around the reference's
    joints with the static feedforward (`oc_drake.actions`). The PD gains are `g1.KP`, `g1.KD`; one
    tick every `CONTROL_PERIOD_S`.

    Raises:
        InvalidPolicyError: ``action_mode`` is not one of `oc_drake.actions.ACTION_MODES`.
    """
    if action_mode not in ACTION_MODES:
        raise _bad("action_mode", f"expected one of {', '.join(map(repr, ACTION_MODES))}, found {_show(action_mode)}")
    spec = ObservationSpec()
    blocks = tuple((b.name, b.size) for b in spec.blocks if b.start < spec.policy_size)
    if uses_reference(action_mode):
        blocks += (RESIDUAL_OBSERVATION_BLOCK,)
    return PolicyMetadata(
        joint_names=spec.joint_names,
        default_pose=g1.NOMINAL_POSES[g1.DEFAULT_POSE],
        action_scale=g1.ACTION_SCALE,
        action_mode=action_mode,
        observation_blocks=blocks,
        control_period_s=CONTROL_PERIOD_S,
        kp=g1.KP,
        kd=g1.KD,
        input_name="observation",
        input_size=sum(size for _, size in blocks),
        output_name="action",
        output_size=g1.NUM_JOINTS,
    )


def _first_difference(found: tuple[Any, ...], expected: tuple[Any, ...]) -> int | None:
    for i, (a, b) in enumerate(zip(found, expected, strict=False)):
        if a != b:
            return i
    return None


def check_matches(found: PolicyMetadata, expected: PolicyMetadata) -> None:
    """Refuse ``found`` unless it describes the policy ``expected`` runs.

    Names, sizes, the mode and the block layout must be equal; the control period and the per-joint
    arrays equal to a relative 1e-9. The mode is compared first, after the format version: it decides
    the observation layout, so a file in the other mode is refused for its mode, not its sizes.

    Raises:
        InvalidPolicyError: naming the first field that differs (and the index within it), with the
            expected and the found value.
    """
    for name in ("format_version", "action_mode", "input_name", "input_size", "output_name", "output_size"):
        if getattr(found, name) != getattr(expected, name):
            raise _bad(name, f"expected {_show(getattr(expected, name))}, found {_show(getattr(found, name))}")
    if not math.isclose(found.control_period_s, expected.control_period_s, rel_tol=1e-9):
        raise _bad("control_period_s", f"expected {expected.control_period_s!r}, found {found.control_period_s!r}")
    for name in ("joint_names", "observation_blocks"):
        a, b = getattr(found, name), getattr(expected, name)
        i = _first_difference(a, b)
        if i is not None:
            raise _bad(f"{name}[{i}]", f"expected {_show(b[i])}, found {_show(a[i])}")
        if len(a) != len(b):
            raise _bad(name, f"expected {len(b)} entries, found {len(a)}")
    for name in _PER_JOINT:
        a, b = getattr(found, name), getattr(expected, name)
        close = np.isclose(a, b, rtol=_RTOL, atol=_ATOL)
        if not np.all(close):
            j = int(np.flatnonzero(~close)[0])
            raise _bad(f"{name}[{j}]", f"expected {float(b[j])!r}, found {float(a[j])!r} (joint {expected.joint_names[j]})")
