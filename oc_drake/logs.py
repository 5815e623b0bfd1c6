"""The MCAP format of a run: `RunLogWriter` writes one, `read_run_log` reads it back into arrays.

Every message is protobuf (message encoding ``protobuf``); each channel's schema is a serialized
``FileDescriptorSet`` (schema encoding ``protobuf``) holding every ``.proto`` file its message type
needs, so any MCAP reader, Foxglove included, decodes the file with the descriptors it carries
(`oc_drake.proto.run_log` lists the messages). Chunks are zstd-compressed, about `CHUNK_SIZE`
bytes of messages each. Log and publish times, and every message's ``timestamp``, are integer
nanoseconds of simulation time (``round(t * 1e9)``). The topics:

- ``/robot/state``: ``oc_drake.RobotState``: ``base_position`` (3, m), ``base_quaternion`` (4, w x y z),
  ``base_linear_velocity`` (3, m/s), ``base_angular_velocity`` (3, rad/s), ``joint_positions`` (29, rad)
  and ``joint_velocities`` (29, rad/s), in `g1.JOINT_NAMES` order; float64.
- ``/tf``: ``foxglove.FrameTransforms``: the world poses of the pelvis and `g1.TRACKED_BODIES`
  (one message per `RunLogWriter.write_robot`), parent frame ``world``, for Foxglove's 3D panel.
- ``/objects``: ``foxglove.FrameTransforms``: one transform per object, in scene order, its child
  frame the object's name (an empty message when the scene has no objects).
- ``/contact_flow``: ``oc_drake.ContactFlow``: ``values`` (539), the policy's contact-flow input,
  in float32: the precision the policy reads it in (`oc_drake.policy` feeds the network float32).
- ``/action``: ``oc_drake.Action``: ``values`` (29, rad), the joint targets; float64.
- ``/monitor/deviation``: ``oc_drake.MonitorDeviation``: ``deviation`` (m) and ``replan_request``.
- ``/events``: ``foxglove.Log`` (level INFO, name ``oc_drake``): a plan, a stage change, a replan, a
  failure; its ``timestamp`` is the event's control tick (tick x 20 ms), its log time the publish
  that wrote it.

A metadata record ``oc_drake.run_log`` names the joint order, the tracked bodies and the flow's
layout. Every float64 reads back bit-exact, NaN and infinities included; the flow reads back as
the float32 it was written as.

The readers go through the file from its start, so a log that ends early (its run killed before
`RunLogWriter.close`, a copy cut short) still reads: up to the last complete chunk before the cut,
with ``truncated`` set on the `RunLog` and a `TruncatedLogWarning`. A file that does not start as an
MCAP file, one damaged before its end, or one whose topics do not carry this format's schemas
(such as a log of the earlier JSON format) raises `InvalidRunLogError`.
"""

from __future__ import annotations

import math
import os
import struct
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from numpy.typing import ArrayLike, NDArray

from oc_drake.contact_flow import FLOW_SIZE, FRAME_LAYOUT, OFFSETS
from oc_drake.errors import OcDrakeError
from oc_drake.models import g1
from oc_drake.proto import run_log as schemas
from oc_drake.proto import wire
from oc_drake.spatial import rotation_to_quat
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]

ROBOT_TOPIC = "/robot/state"
OBJECTS_TOPIC = "/objects"
FLOW_TOPIC = "/contact_flow"
ACTION_TOPIC = "/action"
DEVIATION_TOPIC = "/monitor/deviation"
EVENTS_TOPIC = "/events"
TF_TOPIC = "/tf"
WORLD_FRAME = "world"
"""The parent frame of every ``/tf`` and ``/objects`` transform."""
EVENT_SOURCE = "oc_drake"
"""The ``name`` of every ``/events`` log message."""

TOPIC_TYPES: dict[str, str] = {
    ROBOT_TOPIC: schemas.ROBOT_STATE,
    OBJECTS_TOPIC: schemas.FRAME_TRANSFORMS,
    FLOW_TOPIC: schemas.CONTACT_FLOW,
    ACTION_TOPIC: schemas.ACTION,
    DEVIATION_TOPIC: schemas.MONITOR_DEVIATION,
    EVENTS_TOPIC: schemas.LOG,
    TF_TOPIC: schemas.FRAME_TRANSFORMS,
}
"""Every topic of a run log, in registration order, and its protobuf message type."""
TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)
"""Every topic of a run log, in registration order."""

CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes of messages the writer gathers before it writes them as one zstd chunk.

About 1.4 s of simulated time of a closed-loop log: what a run killed without closing its log loses.
"""
METADATA_NAME = "oc_drake.run_log"
"""The name of the metadata record that describes the arrays' layouts."""
LOG_LEVEL_INFO = 2
"""``foxglove.Log.Level.INFO``."""
_TICK_NS = round(CONTROL_PERIOD_S * 1e9)


def log_time_ns(t: float) -> int:
    """Simulation time ``t`` (s) as an MCAP log time (integer ns); a `ValueError` if negative or not finite."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"log time must be a finite time >= 0 s, got {t!r}")
    return int(round(float(t) * 1e9))


def _array(values: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    """``values`` as a float64 array of ``shape``; a `ValueError` names ``what`` otherwise."""
    a = np.asarray(values, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    return a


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


_PARENT = wire.string(2, WORLD_FRAME)
_XYZ = (wire.double_key(1), wire.double_key(2), wire.double_key(3))
_XYZW = (*_XYZ, wire.double_key(4))
_POSE = struct.Struct("<" + "B" * 3 + "d" + "Bd" * 2 + "B" * 3 + "d" + "Bd" * 3)
"""A ``FrameTransform``'s translation (field 4, 27 bytes) and rotation (field 5, 36 bytes), every double written."""


def _timestamp_field(ns: int) -> bytes:
    """Field 1, ``timestamp``, of every run-log message but ``FrameTransforms`` (and of ``FrameTransform``)."""
    return wire.length_delimited(1, wire.timestamp(ns))


def _metadata() -> dict[str, str]:
    layout = ", ".join(f"{name} ({size})" for name, size in FRAME_LAYOUT)
    return {
        "joint_names": ",".join(g1.JOINT_NAMES),
        "tracked_bodies": ",".join(g1.TRACKED_BODIES),
        "contact_flow_offsets": ",".join(str(k) for k in OFFSETS),
        "contact_flow_layout": f"{len(OFFSETS)} frames, one per offset (control ticks ahead), each: {layout}",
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
    topic shows in Foxglove. Messages should be written in non-decreasing time. The messages are
    encoded by `oc_drake.proto.wire` into the bytes protobuf's own serializer writes for them.

    Args:
        path: the ``.mcap`` file to create (an existing file is replaced).
        chunk_size: uncompressed bytes of messages per zstd chunk (default `CHUNK_SIZE`).
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = CHUNK_SIZE) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1 byte, got {chunk_size!r}")
        self.path = os.fspath(path)
        self._stream: IO[bytes] | None = open(self.path, "wb")  # closed by close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="oc_drake")
        schema_ids: dict[str, int] = {}
        for name in dict.fromkeys(TOPIC_TYPES.values()):
            schema_ids[name] = self._writer.register_schema(
                name=name, encoding="protobuf", data=schemas.file_descriptor_set(name)
            )
        self._channels = {
            topic: self._writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=schema_ids[name])
            for topic, name in TOPIC_TYPES.items()
        }
        self._writer.add_metadata(METADATA_NAME, _metadata())
        self._child_fields: dict[str, bytes] = {}
        self._stamp_ns = -1
        self._stamp_field = b""

    @property
    def closed(self) -> bool:
        """Whether `close` was called."""
        return self._stream is None

    def _write(self, topic: str, ns: int, data: bytes) -> None:
        if self._stream is None:
            raise RuntimeError(f"run log {self.path} is closed")
        self._writer.add_message(channel_id=self._channels[topic], log_time=ns, data=data, publish_time=ns)

    def _stamp(self, ns: int) -> bytes:
        """`_timestamp_field` of ``ns``, kept for the next message (the messages of one publish share a time)."""
        if ns != self._stamp_ns:
            self._stamp_ns, self._stamp_field = ns, _timestamp_field(ns)
        return self._stamp_field

    def _transforms(
        self, stamp: bytes, names: Sequence[str], positions: list[list[float]], quaternions: list[list[float]]
    ) -> bytes:
        """A ``foxglove.FrameTransforms`` of world poses: ``positions`` (3 each) and ``quaternions`` (w, x, y, z each)."""
        out = []
        head = stamp + _PARENT
        for name, (px, py, pz), (w, x, y, z) in zip(names, positions, quaternions, strict=True):
            child = self._child_fields.get(name)
            if child is None:
                child = self._child_fields[name] = wire.string(3, name)
            if px and py and pz and x and y and z and w:  # no zero (+0.0 or -0.0): every field written
                # translation (field 4, 27 bytes): x y z (fields 1 2 3); rotation (field 5, 36 bytes): x y z w (1 2 3 4)
                pose = _POSE.pack(0x22, 27, 0x09, px, 0x11, py, 0x19, pz, 0x2A, 36, 0x09, x, 0x11, y, 0x19, z, 0x21, w)
            else:
                pose = wire.length_delimited(4, wire.doubles(_XYZ, [px, py, pz])) + wire.length_delimited(
                    5, wire.doubles(_XYZW, [x, y, z, w])
                )
            out.append(wire.length_delimited(1, head + child + pose))
        return b"".join(out)

    def write_robot(self, t: float, snapshot: RobotSnapshot) -> None:
        """``/robot/state`` and the ``/tf`` of the pelvis and the tracked bodies at time ``t`` (s)."""
        s = snapshot.state
        base_position = _array(s.base_position, (3,), "base_position")
        base_quaternion = _array(s.base_quaternion, (4,), "base_quaternion")
        fields = (
            base_position,
            base_quaternion,
            _array(s.base_linear_velocity, (3,), "base_linear_velocity"),
            _array(s.base_angular_velocity, (3,), "base_angular_velocity"),
            _array(s.joint_positions, (g1.NUM_JOINTS,), "joint_positions"),
            _array(s.joint_velocities, (g1.NUM_JOINTS,), "joint_velocities"),
        )
        positions = np.asarray(snapshot.bodies.positions, dtype=np.float64)
        rotations = np.asarray(snapshot.bodies.rotations, dtype=np.float64)
        n = len(g1.TRACKED_BODIES)
        if positions.shape != (n, 3) or rotations.shape != (n, 3, 3):
            raise ValueError(
                f"bodies: expected positions ({n}, 3) and rotations ({n}, 3, 3), got {positions.shape}, {rotations.shape}"
            )
        ns = log_time_ns(t)
        stamp = self._stamp(ns)
        self._write(ROBOT_TOPIC, ns, stamp + b"".join(wire.packed_doubles(i, a) for i, a in enumerate(fields, start=2)))
        tf = self._transforms(
            stamp,
            (g1.BASE_BODY, *g1.TRACKED_BODIES),
            [base_position.tolist(), *positions.tolist()],
            [base_quaternion.tolist(), *_quaternions(rotations)],
        )
        self._write(TF_TOPIC, ns, tf)

    def write_objects(self, t: float, objects: ObjectStates) -> None:
        """``/objects``: the objects' world poses at time ``t`` (s), an empty message when there are none."""
        names = [str(n) for n in objects.names]
        poses = np.asarray(objects.poses, dtype=np.float64)
        if not names and poses.size == 0:
            poses = poses.reshape(0, 7)
        rows = _array(poses, (len(names), 7), "poses").tolist()
        ns = log_time_ns(t)
        self._write(OBJECTS_TOPIC, ns, self._transforms(self._stamp(ns), names, [r[:3] for r in rows], [r[3:] for r in rows]))

    def write_flow(self, t: float, vector: ArrayLike) -> None:
        """``/contact_flow``: the 539-value vector at time ``t`` (s), rounded to float32 (beyond its range: infinite)."""
        values = _array(vector, (FLOW_SIZE,), "contact_flow")
        with np.errstate(over="ignore"):
            single = values.astype(np.float32)
        ns = log_time_ns(t)
        self._write(FLOW_TOPIC, ns, self._stamp(ns) + wire.packed_floats(2, single))

    def write_action(self, t: float, vector: ArrayLike) -> None:
        """``/action``: the 29 joint targets at time ``t`` (s)."""
        values = _array(vector, (g1.NUM_JOINTS,), "action")
        ns = log_time_ns(t)
        self._write(ACTION_TOPIC, ns, self._stamp(ns) + wire.packed_doubles(2, values))

    def write_deviation(self, t: float, deviation: float, request: bool) -> None:
        """``/monitor/deviation``: the monitor's deviation (m) and replan request at time ``t`` (s)."""
        ns = log_time_ns(t)
        self._write(DEVIATION_TOPIC, ns, self._stamp(ns) + wire.double(2, float(deviation)) + wire.integer(3, int(bool(request))))

    def write_event(self, t: float, tick: int, text: str) -> None:
        """``/events``: event ``text`` of control tick ``tick`` (>= 0), logged at time ``t`` (s)."""
        tick = int(tick)
        if tick < 0:
            raise ValueError(f"event tick must be >= 0, got {tick}")
        ns = log_time_ns(t)
        data = (
            _timestamp_field(tick * _TICK_NS)
            + wire.integer(2, LOG_LEVEL_INFO)
            + wire.string(3, str(text))
            + wire.string(4, EVENT_SOURCE)
        )
        self._write(EVENTS_TOPIC, ns, data)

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
        base_position: (N, 3) m.
        base_quaternion: (N, 4) (w, x, y, z).
        base_linear_velocity: (N, 3) m/s.
        base_angular_velocity: (N, 3) rad/s.
        joint_positions: (N, 29) rad, `g1.JOINT_NAMES` order.
        joint_velocities: (N, 29) rad/s.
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
        poses: (N, M, 7) position (m) then quaternion (w, x, y, z), world frame.
    """

    time: FloatArray
    names: tuple[str, ...]
    poses: FloatArray


@dataclass(frozen=True)
class VectorLog:
    """A vector topic (``/contact_flow``, ``/action``), stacked.

    Attributes:
        time: (N,) s.
        values: (N, K): the contact flow's 539 values (float32 values, as float64), or the 29 joint targets (rad).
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


def _decoder(path: str, factory: DecoderFactory, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
    """The protobuf decoder of ``channel``, built by ``factory`` from the descriptors in its ``schema`` record."""
    topic, expected = channel.topic, TOPIC_TYPES[channel.topic]
    if channel.message_encoding != "protobuf":
        earlier = " (a log of oc_drake's earlier JSON format)" if channel.message_encoding == "json" else ""
        raise InvalidRunLogError(
            path, f"topic {topic} has message encoding {channel.message_encoding!r}{earlier}, not 'protobuf'"
        )
    if schema is None or schema.encoding != "protobuf" or schema.name != expected:
        found = "no schema" if schema is None else f"schema {schema.name!r} ({schema.encoding!r})"
        raise InvalidRunLogError(path, f"topic {topic} has {found}, not the protobuf schema {expected!r}")
    try:
        decoder = factory.decoder_for(channel.message_encoding, schema)
    except (McapError, DecodeError, TypeError, ValueError, KeyError) as e:
        raise InvalidRunLogError(path, f"the schema of topic {topic} is not a readable FileDescriptorSet: {e}") from e
    if decoder is None:  # pragma: no cover - the factory decodes every protobuf schema it can read
        raise InvalidRunLogError(path, f"no protobuf decoder for topic {topic}")
    return decoder


def _messages(path: str, reading: _Reading, topics: frozenset[str]) -> Iterator[tuple[str, int, Any]]:
    """The messages of ``topics`` in ``path`` in file order, as (topic, log time ns, decoded protobuf message).

    The file is read as a stream, each message decoded with the descriptors of its channel's
    schema record (`mcap_protobuf.decoder.DecoderFactory`). A parse error at the file's end (a
    cut) ends the messages and marks ``reading`` truncated; one before its end means the file is
    damaged (`InvalidRunLogError`), and so does a message that its schema does not decode.
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            what = "an empty file" if not head else f"not an MCAP file (it starts with {head!r}, not the MCAP magic)"
            raise InvalidRunLogError(path, f"{what}, not a readable MCAP run log")
        f.seek(0)
        records = NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)
        factory = DecoderFactory()
        decoders: dict[int, Callable[[bytes], Any]] = {}
        while True:
            try:
                item = next(records, None)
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
            if item is None:
                return
            schema, channel, message = item
            if channel.topic not in topics:
                continue
            decoder = decoders.get(channel.id)
            if decoder is None:
                decoder = decoders[channel.id] = _decoder(path, factory, schema, channel)
            try:
                decoded = decoder(message.data)
            except DecodeError as e:
                raise InvalidRunLogError(
                    path,
                    f"a {channel.topic} message (log time {message.log_time} ns) does not decode as {TOPIC_TYPES[channel.topic]}: {e}",
                ) from e
            yield channel.topic, message.log_time, decoded


def _warn_truncated(path: str, reading: _Reading, messages: Sequence[tuple[int, Any]]) -> None:
    last = f"up to t = {max(ns for ns, _ in messages) / 1e9:.3f} s" if messages else "no message"
    warnings.warn(
        f"{path}: truncated run log, read {len(messages)} messages ({last}): {reading.reason}", TruncatedLogWarning, stacklevel=3
    )


def read_topic(path: str | os.PathLike[str], topic: str) -> list[tuple[int, Any]]:
    """The messages of ``topic`` in the run log at ``path``, as (log time ns, protobuf message), in file order.

    Each message is decoded with the descriptors the file carries (a message class built from its
    schema record: the fields of `TOPIC_TYPES`' type). A truncated log (see the module docstring)
    gives its messages up to the cut and a `TruncatedLogWarning`.

    Raises:
        ValueError: ``topic`` is not one of `TOPICS`.
        InvalidRunLogError: ``path`` is not a run log (the message names it).
    """
    if topic not in TOPIC_TYPES:
        raise ValueError(f"unknown topic {topic!r} (topics: {', '.join(TOPICS)})")
    p = os.fspath(path)
    reading = _Reading()
    messages = [(ns, m) for _, ns, m in _messages(p, reading, frozenset((topic,)))]
    if reading.truncated:
        _warn_truncated(p, reading, messages)
    return messages


_READ = frozenset(TOPICS) - {TF_TOPIC}
"""The topics `read_run_log` decodes (``/tf`` repeats what ``/robot/state`` holds, for Foxglove)."""


def read_run_log(path: str | os.PathLike[str]) -> RunLog:
    """Read the run log at ``path`` into arrays; a topic without messages gives empty arrays of the right shape.

    A truncated log (see the module docstring) reads up to the cut: `RunLog.truncated` is set and a
    `TruncatedLogWarning` says where the file ends and how far the messages go.

    Raises:
        InvalidRunLogError: ``path`` is not an MCAP run log, or one damaged before its end (the message names it).
    """
    p = os.fspath(path)
    reading = _Reading()
    by_topic: dict[str, list[tuple[int, Any]]] = {t: [] for t in _READ}
    try:
        for topic, ns, message in _messages(p, reading, _READ):
            by_topic[topic].append((ns, message))
        log = _decode(p, by_topic, reading.truncated)
    except InvalidRunLogError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise InvalidRunLogError(p, f"not a readable MCAP run log: {e}") from e
    if reading.truncated:
        _warn_truncated(p, reading, [m for messages in by_topic.values() for m in messages])
    return log


def _times(messages: list[tuple[int, Any]]) -> FloatArray:
    return np.array([ns / 1e9 for ns, _ in messages], dtype=np.float64)


def _poses(message: Any) -> tuple[tuple[str, ...], list[list[float]]]:
    """The child frames of a ``foxglove.FrameTransforms`` and their poses, position then quaternion (w, x, y, z)."""
    names, poses = [], []
    for tf in message.transforms:
        p, q = tf.translation, tf.rotation
        names.append(tf.child_frame_id)
        poses.append([p.x, p.y, p.z, q.w, q.x, q.y, q.z])
    return tuple(names), poses


def _decode(path: str, by_topic: dict[str, list[tuple[int, Any]]], truncated: bool) -> RunLog:
    robot = by_topic[ROBOT_TOPIC]
    fields = (
        ("base_position", (3,)),
        ("base_quaternion", (4,)),
        ("base_linear_velocity", (3,)),
        ("base_angular_velocity", (3,)),
        ("joint_positions", (g1.NUM_JOINTS,)),
        ("joint_velocities", (g1.NUM_JOINTS,)),
    )
    robot_log = RobotLog(
        _times(robot), **{name: _stack([list(getattr(m, name)) for _, m in robot], shape) for name, shape in fields}
    )

    objects = [(ns, *_poses(m)) for ns, m in by_topic[OBJECTS_TOPIC]]
    names: tuple[str, ...] = objects[0][1] if objects else ()
    for ns, these, _ in objects:
        if these != names:
            raise ValueError(f"/objects names change at t = {ns / 1e9} s: {names} then {these}")
    objects_log = ObjectsLog(_times(by_topic[OBJECTS_TOPIC]), names, _stack([poses for _, _, poses in objects], (len(names), 7)))

    def vectors(topic: str, size: int) -> VectorLog:
        messages = by_topic[topic]
        return VectorLog(_times(messages), _stack([list(m.values) for _, m in messages], (size,)))

    deviation = by_topic[DEVIATION_TOPIC]
    deviation_log = DeviationLog(
        _times(deviation),
        np.array([m.deviation for _, m in deviation], dtype=np.float64).reshape(-1),
        np.array([m.replan_request for _, m in deviation], dtype=np.bool_).reshape(-1),
    )
    events = []
    for ns, m in by_topic[EVENTS_TOPIC]:
        tick, rest = divmod(m.timestamp.ToNanoseconds(), _TICK_NS)
        if rest:
            raise ValueError(f"/events at t = {ns / 1e9} s: timestamp {m.timestamp.ToNanoseconds()} ns is not a control tick")
        events.append((ns / 1e9, int(tick), str(m.message)))
    return RunLog(
        path=path,
        robot=robot_log,
        objects=objects_log,
        contact_flow=vectors(FLOW_TOPIC, FLOW_SIZE),
        action=vectors(ACTION_TOPIC, g1.NUM_JOINTS),
        deviation=deviation_log,
        events=tuple(events),
        truncated=truncated,
    )


__all__ = [
    "ACTION_TOPIC",
    "CHUNK_SIZE",
    "DEVIATION_TOPIC",
    "EVENTS_TOPIC",
    "EVENT_SOURCE",
    "FLOW_TOPIC",
    "METADATA_NAME",
    "OBJECTS_TOPIC",
    "ROBOT_TOPIC",
    "TF_TOPIC",
    "TOPICS",
    "TOPIC_TYPES",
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
