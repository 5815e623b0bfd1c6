"""The run log's protobuf schemas: oc_drake's own messages, built at import time, and Foxglove's.

The package ``oc_drake`` (file ``oc_drake/run_log.proto``, proto3) holds, in ``.proto`` terms::

    message RobotState {                              // /robot/state
      google.protobuf.Timestamp timestamp = 1;
      repeated double base_position = 2;              // pelvis origin, world frame, m (3)
      repeated double base_quaternion = 3;            // pelvis orientation, w x y z (4)
      repeated double base_linear_velocity = 4;       // world frame, m/s (3)
      repeated double base_angular_velocity = 5;      // world frame, rad/s (3)
      repeated double joint_positions = 6;            // rad, g1.JOINT_NAMES order (29)
      repeated double joint_velocities = 7;           // rad/s (29)
    }
    message ContactFlow {                             // /contact_flow
      google.protobuf.Timestamp timestamp = 1;
      repeated float values = 2;                      // the 539-value flow, float32 as the policy reads it
    }
    message Action {                                  // /action
      google.protobuf.Timestamp timestamp = 1;
      repeated double values = 2;                     // joint position targets, rad (29)
    }
    message MonitorDeviation {                        // /monitor/deviation
      google.protobuf.Timestamp timestamp = 1;
      double deviation = 2;                           // object deviation from the plan, m
      bool replan_request = 3;
    }

Foxglove's ``foxglove.FrameTransforms`` (``/tf``, ``/objects``) and ``foxglove.Log`` (``/events``)
come from ``foxglove-schemas-protobuf``, so Foxglove's own panels read those topics.
"""

from __future__ import annotations

from typing import Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from mcap_protobuf.schema import build_file_descriptor_set

FILE_NAME = "oc_drake/run_log.proto"
"""The name of oc_drake's ``.proto`` file in the descriptors."""
PACKAGE = "oc_drake"

ROBOT_STATE = "oc_drake.RobotState"
CONTACT_FLOW = "oc_drake.ContactFlow"
ACTION = "oc_drake.Action"
MONITOR_DEVIATION = "oc_drake.MonitorDeviation"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
LOG = "foxglove.Log"

_F = descriptor_pb2.FieldDescriptorProto
_TIMESTAMP = ("timestamp", _F.TYPE_MESSAGE, _F.LABEL_OPTIONAL, ".google.protobuf.Timestamp")


def _repeated(name: str, kind: int) -> tuple[str, int, int, str]:
    return (name, kind, _F.LABEL_REPEATED, "")


def _single(name: str, kind: int) -> tuple[str, int, int, str]:
    return (name, kind, _F.LABEL_OPTIONAL, "")


_MESSAGES: dict[str, tuple[tuple[str, int, int, str], ...]] = {
    "RobotState": (
        _TIMESTAMP,
        _repeated("base_position", _F.TYPE_DOUBLE),
        _repeated("base_quaternion", _F.TYPE_DOUBLE),
        _repeated("base_linear_velocity", _F.TYPE_DOUBLE),
        _repeated("base_angular_velocity", _F.TYPE_DOUBLE),
        _repeated("joint_positions", _F.TYPE_DOUBLE),
        _repeated("joint_velocities", _F.TYPE_DOUBLE),
    ),
    "ContactFlow": (_TIMESTAMP, _repeated("values", _F.TYPE_FLOAT)),
    "Action": (_TIMESTAMP, _repeated("values", _F.TYPE_DOUBLE)),
    "MonitorDeviation": (_TIMESTAMP, _single("deviation", _F.TYPE_DOUBLE), _single("replan_request", _F.TYPE_BOOL)),
}
"""Each message's fields in number order (1, 2, ...): name, type, label, message type name."""


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """A new ``FileDescriptorProto`` of oc_drake's run-log messages (see the module docstring)."""
    fd = descriptor_pb2.FileDescriptorProto(
        name=FILE_NAME, package=PACKAGE, syntax="proto3", dependency=[timestamp_pb2.DESCRIPTOR.name]
    )
    for message, fields in _MESSAGES.items():
        m = fd.message_type.add(name=message)
        for number, (name, kind, label, type_name) in enumerate(fields, start=1):
            field = m.field.add(name=name, number=number, type=kind, label=label, json_name=_json_name(name))
            if type_name:
                field.type_name = type_name
    return fd


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(part.capitalize() for part in rest)


def _pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    timestamp = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(timestamp)
    pool.Add(timestamp)
    pool.Add(file_descriptor())
    return pool


_POOL = _pool()
_CLASSES: dict[str, Any] = {
    f"{PACKAGE}.{name}": message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}")) for name in _MESSAGES
}
_CLASSES[FRAME_TRANSFORMS] = FrameTransforms
_CLASSES[LOG] = Log

MESSAGE_TYPES: tuple[str, ...] = tuple(_CLASSES)
"""Every message type a run log holds, by full name."""


def message_class(full_name: str) -> Any:
    """The protobuf message class of ``full_name`` (one of `MESSAGE_TYPES`); a `KeyError` names the known ones."""
    try:
        return _CLASSES[full_name]
    except KeyError:
        raise KeyError(f"no run-log message type {full_name!r} (known: {', '.join(MESSAGE_TYPES)})") from None


def file_descriptor_set(full_name: str) -> bytes:
    """The serialized ``FileDescriptorSet`` that describes ``full_name``: its file and every file it imports.

    This is an MCAP ``protobuf`` schema record's data: dependencies come before the files that import them.
    """
    return bytes(build_file_descriptor_set(message_class(full_name)).SerializeToString())


__all__ = [
    "ACTION",
    "CONTACT_FLOW",
    "FILE_NAME",
    "FRAME_TRANSFORMS",
    "LOG",
    "MESSAGE_TYPES",
    "MONITOR_DEVIATION",
    "PACKAGE",
    "ROBOT_STATE",
    "file_descriptor",
    "file_descriptor_set",
    "message_class",
]
