"""The MCAP format of a run: `RunLogWriter` writes one, `read_run_log` reads it back into arrays.

Every message is JSON (message encoding ``json``) with a JSON schema (schema encoding
``jsonschema``), so Foxglove shows the topics without plugins. Log and publish times are
integer nanoseconds of simulation time (``round(t * 1e9)``). The topics:

- ``/robot/state``: ``time`` (s), ``base_position`` (3), ``base_quaternion`` (4, w x y z),
  ``base_linear_velocity`` (3), ``base_angular_velocity`` (3), ``joint_positions`` (29) and
  ``joint_velocities`` (29), in `g1.JOINT_NAMES` order (listed in the schema's description).
- ``/objects``: ``names`` and ``poses`` (M, 7): position then quaternion (w x y z).
- ``/contact_flow``: ``values`` (539), the policy's contact-flow input.
- ``/action``: ``values`` (29), the joint targets.
- ``/monitor/deviation``: ``deviation`` (m) and ``replan_request`` (bool).
- ``/events``: ``tick`` and ``text`` (a plan, a stage change, a replan, a failure).
- ``/tf``: ``foxglove.FrameTransforms``: the world poses of the pelvis and `g1.TRACKED_BODIES`
  (one message per `RunLogWriter.write_robot`) and of every object (one per
  `RunLogWriter.write_objects`), parent frame ``world``, for Foxglove's 3D panel.

Floats are written with Python's shortest round-trip ``repr``, so they read back bit-exact;
a non-finite value is written as ``null`` (strict JSON has no NaN) and reads back as NaN.

The readers go through the file from its start, so a log that ends early (its run killed before
`RunLogWriter.close`, a copy cut short) still reads: up to the last complete chunk before the cut
(the writer keeps about 1 MB of messages in memory before it writes them as one chunk), with
``truncated`` set on the `RunLog` and a `TruncatedLogWarning`. A file that does not start as an
MCAP file, or one damaged before its end, raises `InvalidRunLogError`.
"""

from __future__ import annotations

import json
import math
import os
import struct
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from numpy.typing import ArrayLike, NDArray

from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.errors import OcDrakeError
from oc_drake.models import g1
from oc_drake.spatial import rotation_to_quat
from oc_drake.state import ObjectStates, RobotSnapshot

FloatArray = NDArray[np.float64]

ROBOT_TOPIC = "/robot/state"
OBJECTS_TOPIC = "/objects"
FLOW_TOPIC = "/contact_flow"
ACTION_TOPIC = "/action"
DEVIATION_TOPIC = "/monitor/deviation"
EVENTS_TOPIC = "/events"
TF_TOPIC = "/tf"
WORLD_FRAME = "world"
"""The parent frame of every ``/tf`` transform."""

_NUMBER = {"type": ["number", "null"]}
_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
"""A message as compact strict JSON (floats in Python's shortest round-trip ``repr``)."""


def _array(size: int | None, description: str) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "array", "items": _NUMBER, "description": description}
    if size is not None:
        schema.update(minItems=size, maxItems=size)
    return schema


def _object(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


_JOINTS = ", ".join(g1.JOINT_NAMES)

_ROBOT_SCHEMA = _object(
    "oc_drake.RobotState",
    f"The G1's floating-base state. Joint arrays are in this order: {_JOINTS}.",
    {
        "time": {"type": "number", "description": "simulation time, s"},
        "base_position": _array(3, "pelvis origin in the world, m"),
        "base_quaternion": _array(4, "pelvis orientation (w, x, y, z)"),
        "base_linear_velocity": _array(3, "pelvis origin velocity, world frame, m/s"),
        "base_angular_velocity": _array(3, "pelvis angular velocity, world frame, rad/s"),
        "joint_positions": _array(g1.NUM_JOINTS, f"joint positions, rad, in order: {_JOINTS}"),
        "joint_velocities": _array(g1.NUM_JOINTS, f"joint velocities, rad/s, in order: {_JOINTS}"),
    },
)
_OBJECTS_SCHEMA = _object(
    "oc_drake.ObjectStates",
    "Poses of the scene's movable objects.",
    {
        "names": {"type": "array", "items": {"type": "string"}, "description": "object names, in scene order"},
        "poses": {
            "type": "array",
            "items": _array(7, "position (m) then quaternion (w, x, y, z), world frame"),
            "description": "one pose per name",
        },
    },
)
_FLOW_SCHEMA = _object(
    "oc_drake.ContactFlow",
    "The 539-value contact flow (11 look-ahead frames of 49 values).",
    {"values": _array(FLOW_SIZE, "the contact-flow vector")},
)
_ACTION_SCHEMA = _object(
    "oc_drake.Action",
    f"The policy's joint targets, rad, in order: {_JOINTS}.",
    {"values": _array(g1.NUM_JOINTS, f"joint position targets, rad, in order: {_JOINTS}")},
)
_DEVIATION_SCHEMA = _object(
    "oc_drake.MonitorDeviation",
    "The failure monitor's output.",
    {
        "deviation": {"type": ["number", "null"], "description": "object deviation from the plan, m"},
        "replan_request": {"type": "boolean", "description": "whether a replan is requested"},
    },
)
_EVENTS_SCHEMA = _object(
    "oc_drake.Event",
    "A run event: a plan, a stage change, a replan, a failure.",
    {
        "tick": {"type": "integer", "description": "control tick (20 ms) of the event"},
        "text": {"type": "string", "description": "what happened"},
    },
)


def _vector3(description: str) -> dict[str, Any]:
    return {
        "title": "foxglove.Vector3",
        "description": description,
        "type": "object",
        "properties": {axis: {"type": "number", "description": f"{axis} coordinate length"} for axis in "xyz"},
    }


FRAME_TRANSFORMS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "$comment": "Generated by https://github.com/foxglove/schemas",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": {
                        "type": "object",
                        "title": "time",
                        "properties": {
                            "sec": {"type": "integer", "minimum": 0},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
                        },
                        "description": "Timestamp of transform",
                    },
                    "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": _vector3("Translation component of the transform"),
                    "rotation": {
                        "title": "foxglove.Quaternion",
                        "description": "Rotation component of the transform",
                        "type": "object",
                        "properties": {axis: {"type": "number", "description": f"{axis} value"} for axis in "xyzw"},
                    },
                },
            },
            "description": "Array of transforms",
        }
    },
}
"""Foxglove's ``foxglove.FrameTransforms`` JSON schema (the ``/tf`` topic)."""

_TOPICS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    (ROBOT_TOPIC, "oc_drake.RobotState", _ROBOT_SCHEMA),
    (OBJECTS_TOPIC, "oc_drake.ObjectStates", _OBJECTS_SCHEMA),
    (FLOW_TOPIC, "oc_drake.ContactFlow", _FLOW_SCHEMA),
    (ACTION_TOPIC, "oc_drake.Action", _ACTION_SCHEMA),
    (DEVIATION_TOPIC, "oc_drake.MonitorDeviation", _DEVIATION_SCHEMA),
    (EVENTS_TOPIC, "oc_drake.Event", _EVENTS_SCHEMA),
    (TF_TOPIC, "foxglove.FrameTransforms", FRAME_TRANSFORMS_SCHEMA),
)
TOPICS: tuple[str, ...] = tuple(topic for topic, _, _ in _TOPICS)
"""Every topic of a run log, in registration order."""


def log_time_ns(t: float) -> int:
    """Simulation time ``t`` (s) as an MCAP log time (integer ns); a `ValueError` if negative or not finite."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"log time must be a finite time >= 0 s, got {t!r}")
    return int(round(float(t) * 1e9))


def _floats(values: ArrayLike, shape: tuple[int, ...], what: str) -> list[Any]:
    """``values`` as nested Python floats of ``shape`` (a non-finite value stays: `_write` writes it as ``null``)."""
    a = np.asarray(values, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    return a.tolist()  # type: ignore[no-any-return]


def _nulls(message: Any) -> Any:
    """``message`` with every non-finite float replaced by ``None`` (strict JSON has no NaN)."""
    if isinstance(message, float):
        return message if math.isfinite(message) else None
    if isinstance(message, dict):
        return {k: _nulls(v) for k, v in message.items()}
    if isinstance(message, list):
        return [_nulls(v) for v in message]
    return message


def _quaternions(rotations: FloatArray) -> list[list[float]]:
    """`spatial.rotation_to_quat` of (B, 3, 3) rotations as (w, x, y, z) lists, the same operations in Python floats.

    numpy's per-call cost dominates on a few 3 x 3 matrices; a non-finite entry falls back to numpy.
    """
    flat = rotations.reshape(-1).tolist()
    if not math.isfinite(sum(flat)):
        return rotation_to_quat(rotations).tolist()  # type: ignore[no-any-return]
    out = []
    for i in range(0, len(flat), 9):
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = flat[i : i + 9]
        t = (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22)
        k = max(range(4), key=t.__getitem__)  # the first largest, as np.argmax
        s = math.sqrt(max(t[k], 1e-300)) * 2
        if k == 0:
            q = [s / 4, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
        elif k == 1:
            q = [(m21 - m12) / s, s / 4, (m01 + m10) / s, (m02 + m20) / s]
        elif k == 2:
            q = [(m02 - m20) / s, (m01 + m10) / s, s / 4, (m12 + m21) / s]
        else:
            q = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, s / 4]
        if q[0] < 0:
            q = [-v for v in q]
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        out.append([v / n for v in q])
    return out


def _transform(ns: int, child: str, p: list[float], q: list[float]) -> dict[str, Any]:
    """One ``foxglove.FrameTransform``: position ``p`` (3) and quaternion ``q`` (w, x, y, z), Python floats."""
    w, x, y, z = q
    return {
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": child,
        "translation": {"x": p[0], "y": p[1], "z": p[2]},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }


class InvalidRunLogError(OcDrakeError, ValueError):
    """A file that `read_run_log` or `read_topic` cannot read as a run log; the one-line message names the file.

    Attributes:
        path: the file.
        reason: what is wrong with it.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = " ".join(reason.split())
        super().__init__(f"{path}: {self.reason}")


class TruncatedLogWarning(UserWarning):
    """`read_run_log` or `read_topic` read a log that ends before its MCAP footer, up to where it ends."""


class RunLogWriter:
    """Writes a run log (see the module docstring for the topics); a context manager that closes it.

    Every topic's schema and channel is registered when the file is opened, so even an unused
    topic shows in Foxglove. Messages should be written in non-decreasing time.

    Args:
        path: the ``.mcap`` file to create (an existing file is replaced).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self._stream: IO[bytes] | None = open(self.path, "wb")  # closed by close()
        self._writer = Writer(self._stream)
        self._writer.start(profile="", library="oc_drake")
        self._channels: dict[str, int] = {}
        for topic, name, schema in _TOPICS:
            schema_id = self._writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)

    @property
    def closed(self) -> bool:
        """Whether `close` was called."""
        return self._stream is None

    def _write(self, topic: str, t: float, message: dict[str, Any]) -> int:
        if self._stream is None:
            raise RuntimeError(f"run log {self.path} is closed")
        ns = log_time_ns(t)
        try:
            text = _ENCODE(message)
        except ValueError:  # a non-finite float: written as null
            text = _ENCODE(_nulls(message))
        self._writer.add_message(channel_id=self._channels[topic], log_time=ns, data=text.encode(), publish_time=ns)
        return ns

    def write_robot(self, t: float, snapshot: RobotSnapshot) -> None:
        """``/robot/state`` and the ``/tf`` of the pelvis and the tracked bodies at time ``t`` (s)."""
        s = snapshot.state
        base_position = _floats(s.base_position, (3,), "base_position")
        base_quaternion = _floats(s.base_quaternion, (4,), "base_quaternion")
        ns = self._write(
            ROBOT_TOPIC,
            t,
            {
                "time": float(t),
                "base_position": base_position,
                "base_quaternion": base_quaternion,
                "base_linear_velocity": _floats(s.base_linear_velocity, (3,), "base_linear_velocity"),
                "base_angular_velocity": _floats(s.base_angular_velocity, (3,), "base_angular_velocity"),
                "joint_positions": _floats(s.joint_positions, (g1.NUM_JOINTS,), "joint_positions"),
                "joint_velocities": _floats(s.joint_velocities, (g1.NUM_JOINTS,), "joint_velocities"),
            },
        )
        positions = np.asarray(snapshot.bodies.positions, dtype=np.float64)
        rotations = np.asarray(snapshot.bodies.rotations, dtype=np.float64)
        n = len(g1.TRACKED_BODIES)
        if positions.shape != (n, 3) or rotations.shape != (n, 3, 3):
            raise ValueError(
                f"bodies: expected positions ({n}, 3) and rotations ({n}, 3, 3), got {positions.shape}, {rotations.shape}"
            )
        transforms = [_transform(ns, g1.BASE_BODY, base_position, base_quaternion)]
        transforms += [
            _transform(ns, name, p, q)
            for name, p, q in zip(g1.TRACKED_BODIES, positions.tolist(), _quaternions(rotations), strict=True)
        ]
        self._write(TF_TOPIC, t, {"transforms": transforms})

    def write_objects(self, t: float, objects: ObjectStates) -> None:
        """``/objects`` and, when there are objects, their ``/tf`` at time ``t`` (s)."""
        names = [str(n) for n in objects.names]
        poses = np.asarray(objects.poses, dtype=np.float64)
        if not names and poses.size == 0:
            poses = poses.reshape(0, 7)
        rows = _floats(poses, (len(names), 7), "poses")
        ns = self._write(OBJECTS_TOPIC, t, {"names": names, "poses": rows})
        if names:
            transforms = [_transform(ns, name, row[:3], row[3:]) for name, row in zip(names, rows, strict=True)]
            self._write(TF_TOPIC, t, {"transforms": transforms})

    def write_flow(self, t: float, vector: ArrayLike) -> None:
        """``/contact_flow``: the 539-value vector at time ``t`` (s)."""
        self._write(FLOW_TOPIC, t, {"values": _floats(vector, (FLOW_SIZE,), "contact_flow")})

    def write_action(self, t: float, vector: ArrayLike) -> None:
        """``/action``: the 29 joint targets at time ``t`` (s)."""
        self._write(ACTION_TOPIC, t, {"values": _floats(vector, (g1.NUM_JOINTS,), "action")})

    def write_deviation(self, t: float, deviation: float, request: bool) -> None:
        """``/monitor/deviation``: the monitor's deviation (m) and replan request at time ``t`` (s)."""
        d = float(deviation)
        self._write(DEVIATION_TOPIC, t, {"deviation": d if np.isfinite(d) else None, "replan_request": bool(request)})

    def write_event(self, t: float, tick: int, text: str) -> None:
        """``/events``: event ``text`` of control tick ``tick``, logged at time ``t`` (s)."""
        self._write(EVENTS_TOPIC, t, {"tick": int(tick), "text": str(text)})

    def close(self) -> None:
        """Write the summary and close the file; calling it again does nothing."""
        if self._stream is None:
            return
        try:
            self._writer.finish()
        finally:
            self._stream.close()
            self._stream = None

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class RobotLog:
    """``/robot/state``, stacked.

    Attributes:
        time: (N,) s.
        base_position: (N, 3).
        base_quaternion: (N, 4) (w, x, y, z).
        base_linear_velocity: (N, 3).
        base_angular_velocity: (N, 3).
        joint_positions: (N, 29), `g1.JOINT_NAMES` order.
        joint_velocities: (N, 29).
    """

    time: FloatArray
    base_position: FloatArray
    base_quaternion: FloatArray
    base_linear_velocity: FloatArray
    base_angular_velocity: FloatArray
    joint_positions: FloatArray
    joint_velocities: FloatArray


@dataclass(frozen=True)
class ObjectsLog:
    """``/objects``, stacked (the names must be the same in every message).

    Attributes:
        time: (N,) s.
        names: the object names (``()`` when there is no message).
        poses: (N, M, 7) position then quaternion (w, x, y, z).
    """

    time: FloatArray
    names: tuple[str, ...]
    poses: FloatArray


@dataclass(frozen=True)
class VectorLog:
    """A vector topic (``/contact_flow``, ``/action``), stacked.

    Attributes:
        time: (N,) s.
        values: (N, K).
    """

    time: FloatArray
    values: FloatArray


@dataclass(frozen=True)
class DeviationLog:
    """``/monitor/deviation``, stacked.

    Attributes:
        time: (N,) s.
        deviation: (N,) m.
        replan_request: (N,) bool.
    """

    time: FloatArray
    deviation: FloatArray
    replan_request: NDArray[np.bool_]


@dataclass(frozen=True)
class RunLog:
    """A run log read back by `read_run_log`: each topic's messages, in file order, as arrays.

    Attributes:
        path: the file read.
        robot: ``/robot/state``.
        objects: ``/objects``.
        contact_flow: ``/contact_flow`` (values (N, 539)).
        action: ``/action`` (values (N, 29)).
        deviation: ``/monitor/deviation``.
        events: ``/events`` as (time s, tick, text).
        truncated: whether the file ends before its MCAP footer (a run killed before its log was
            closed, a copy cut short); the arrays then hold the messages of every complete chunk
            before the cut.
    """

    path: str
    robot: RobotLog
    objects: ObjectsLog
    contact_flow: VectorLog
    action: VectorLog
    deviation: DeviationLog
    events: tuple[tuple[float, int, str], ...]
    truncated: bool = False


def _stack(rows: Sequence[Any], trailing: tuple[int, ...]) -> FloatArray:
    if not rows:
        return np.zeros((0,) + trailing)
    a = np.array(rows, dtype=np.float64)
    if a.size == 0 and a.ndim >= 1 and 0 in trailing:
        a = a.reshape((len(rows),) + trailing)
    if a.shape[1:] != trailing:
        raise ValueError(f"expected rows of shape {trailing}, got {a.shape[1:]}")
    return a


_MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes an MCAP file starts (and ends) with."""
_PARSE_ERRORS = (McapError, struct.error, ValueError, EOFError, RuntimeError, zstandard.ZstdError)
"""What the mcap stream reader raises on bytes it cannot parse (a cut record, a chunk that fails its CRC)."""


@dataclass
class _Reading:
    """Where a read of a log stopped: ``truncated`` when the file ends before its footer, and how."""

    truncated: bool = False
    reason: str = ""


def _messages(path: str, reading: _Reading) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """The run-log messages of ``path`` in file order, as (topic, log time ns, decoded message).

    The file is read as a stream: a parse error at its end (a cut) ends the messages and marks
    ``reading`` truncated; one before its end means the file is damaged (`InvalidRunLogError`).
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            what = "an empty file" if not head else f"not an MCAP file (it starts with {head!r}, not the MCAP magic)"
            raise InvalidRunLogError(path, f"{what}, not a readable MCAP run log")
        f.seek(0)
        records = StreamReader(f, validate_crcs=True).records
        channels: dict[int, Channel] = {}
        while True:
            try:
                record = next(records, None)
            except _PARSE_ERRORS as e:
                where = f.tell()
                name = "struct.error" if isinstance(e, struct.error) else type(e).__name__
                why = f"{name}: {e}" if str(e) else name
                if where < size:
                    raise InvalidRunLogError(
                        path, f"damaged at byte {where} of {size} ({why}), not a readable MCAP run log"
                    ) from e
                reading.truncated = True
                reading.reason = f"the file ends at byte {size}, before its MCAP footer ({why})"
                return
            if record is None:
                return
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise InvalidRunLogError(path, f"a message on channel {record.channel_id}, which no channel record declares")
                if channel.topic not in TOPICS:
                    continue
                if channel.message_encoding != "json":
                    raise InvalidRunLogError(
                        path, f"topic {channel.topic} has message encoding {channel.message_encoding!r}, not 'json'"
                    )
                yield channel.topic, record.log_time, json.loads(record.data)


def _warn_truncated(path: str, reading: _Reading, messages: Sequence[tuple[int, Any]]) -> None:
    last = f"up to t = {max(ns for ns, _ in messages) / 1e9:.3f} s" if messages else "no message"
    warnings.warn(
        f"{path}: truncated run log, read {len(messages)} messages ({last}): {reading.reason}", TruncatedLogWarning, stacklevel=3
    )


def read_topic(path: str | os.PathLike[str], topic: str) -> list[tuple[int, dict[str, Any]]]:
    """The decoded messages of ``topic`` in the run log at ``path``, as (log time ns, message), in file order.

    A truncated log (see the module docstring) gives its messages up to the cut and a `TruncatedLogWarning`.

    Raises:
        ValueError: ``topic`` is not one of `TOPICS`.
        InvalidRunLogError: ``path`` is not a run log (the message names it).
    """
    if topic not in TOPICS:
        raise ValueError(f"unknown topic {topic!r} (topics: {', '.join(TOPICS)})")
    p = os.fspath(path)
    reading = _Reading()
    try:
        messages = [(ns, m) for name, ns, m in _messages(p, reading) if name == topic]
    except InvalidRunLogError:
        raise
    except ValueError as e:  # a message that is not JSON
        raise InvalidRunLogError(p, f"not a readable MCAP run log: {e}") from e
    if reading.truncated:
        _warn_truncated(p, reading, messages)
    return messages


def read_run_log(path: str | os.PathLike[str]) -> RunLog:
    """Read the run log at ``path`` into arrays; a topic without messages gives empty arrays of the right shape.

    A truncated log (see the module docstring) reads up to the cut: `RunLog.truncated` is set and a
    `TruncatedLogWarning` says where the file ends and how far the messages go.

    Raises:
        InvalidRunLogError: ``path`` is not an MCAP run log, or one damaged before its end (the message names it).
    """
    p = os.fspath(path)
    reading = _Reading()
    by_topic: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in TOPICS}
    try:
        for topic, ns, message in _messages(p, reading):
            by_topic[topic].append((ns, message))
        log = _decode(p, by_topic, reading.truncated)
    except InvalidRunLogError:
        raise
    except (ValueError, KeyError, TypeError) as e:
        raise InvalidRunLogError(p, f"not a readable MCAP run log: {e}") from e
    if reading.truncated:
        _warn_truncated(p, reading, [m for messages in by_topic.values() for m in messages])
    return log


def _times(messages: list[tuple[int, dict[str, Any]]]) -> FloatArray:
    return np.array([ns / 1e9 for ns, _ in messages], dtype=np.float64)


def _decode(path: str, by_topic: dict[str, list[tuple[int, dict[str, Any]]]], truncated: bool) -> RunLog:
    robot = by_topic[ROBOT_TOPIC]
    fields = (
        ("base_position", (3,)),
        ("base_quaternion", (4,)),
        ("base_linear_velocity", (3,)),
        ("base_angular_velocity", (3,)),
        ("joint_positions", (g1.NUM_JOINTS,)),
        ("joint_velocities", (g1.NUM_JOINTS,)),
    )
    robot_log = RobotLog(_times(robot), **{name: _stack([m[name] for _, m in robot], shape) for name, shape in fields})

    objects = by_topic[OBJECTS_TOPIC]
    names: tuple[str, ...] = tuple(objects[0][1]["names"]) if objects else ()
    for ns, m in objects:
        if tuple(m["names"]) != names:
            raise ValueError(f"/objects names change at t = {ns / 1e9} s: {names} then {tuple(m['names'])}")
    objects_log = ObjectsLog(_times(objects), names, _stack([m["poses"] for _, m in objects], (len(names), 7)))

    def vectors(topic: str, size: int) -> VectorLog:
        messages = by_topic[topic]
        return VectorLog(_times(messages), _stack([m["values"] for _, m in messages], (size,)))

    deviation = by_topic[DEVIATION_TOPIC]
    deviation_log = DeviationLog(
        _times(deviation),
        np.array([m["deviation"] for _, m in deviation], dtype=np.float64).reshape(-1),
        np.array([bool(m["replan_request"]) for _, m in deviation], dtype=np.bool_).reshape(-1),
    )
    events = tuple((ns / 1e9, int(m["tick"]), str(m["text"])) for ns, m in by_topic[EVENTS_TOPIC])
    return RunLog(
        path=path,
        robot=robot_log,
        objects=objects_log,
        contact_flow=vectors(FLOW_TOPIC, FLOW_SIZE),
        action=vectors(ACTION_TOPIC, g1.NUM_JOINTS),
        deviation=deviation_log,
        events=events,
        truncated=truncated,
    )


__all__ = [
    "ACTION_TOPIC",
    "DEVIATION_TOPIC",
    "EVENTS_TOPIC",
    "FLOW_TOPIC",
    "FRAME_TRANSFORMS_SCHEMA",
    "OBJECTS_TOPIC",
    "ROBOT_TOPIC",
    "TF_TOPIC",
    "TOPICS",
    "WORLD_FRAME",
    "DeviationLog",
    "InvalidRunLogError",
    "ObjectsLog",
    "RobotLog",
    "RunLog",
    "RunLogWriter",
    "TruncatedLogWarning",
    "VectorLog",
    "log_time_ns",
    "read_run_log",
    "read_topic",
]
