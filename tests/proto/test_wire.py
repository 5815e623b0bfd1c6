"""The wire encoder against protobuf's own serializer (the reference), field kind by field kind."""

from __future__ import annotations

import math

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from google.protobuf.timestamp_pb2 import Timestamp
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from oc_drake.proto import run_log, wire

Action = run_log.message_class(run_log.ACTION)
ContactFlow = run_log.message_class(run_log.CONTACT_FLOW)
MonitorDeviation = run_log.message_class(run_log.MONITOR_DEVIATION)
Log = run_log.message_class(run_log.LOG)

SPECIAL = [0.0, -0.0, 1.0, -1.5, math.nan, math.inf, -math.inf, 5e-324, 1.7976931348623157e308, 1e-310]


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=-(2**63), max_value=2**63 - 1))
def test_varint_fields_are_protobufs_int64(value):
    assert wire.integer(1, value) == Timestamp(seconds=value).SerializeToString()


def test_varints_by_hand():
    assert wire.varint(0) == b"\x00" and wire.varint(1) == b"\x01" and wire.varint(300) == b"\xac\x02"
    assert wire.varint(-1) == b"\xff" * 9 + b"\x01"
    assert wire.key(2, 2) == b"\x12" and wire.key(16, 0) == b"\x80\x01"


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL)), st.booleans())
def test_double_and_bool_fields_are_protobufs(value, request):
    expected = MonitorDeviation(deviation=value, replan_request=request).SerializeToString()
    assert wire.double(2, value) + wire.integer(3, int(request)) == expected


def test_only_positive_zero_is_left_out():
    assert wire.double(2, 0.0) == b"" and wire.double(2, -0.0) == b"\x11" + b"\x00" * 7 + b"\x80"
    assert MonitorDeviation(deviation=-0.0).SerializeToString() == wire.double(2, -0.0)


@settings(max_examples=100, deadline=None)
@given(hnp.arrays(np.float64, st.integers(0, 40), elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_packed_doubles_are_protobufs(values):
    assert wire.packed_doubles(2, values) == Action(values=values.tolist()).SerializeToString()


@settings(max_examples=100, deadline=None)
@given(hnp.arrays(np.float32, st.integers(0, 600), elements=st.floats(allow_nan=True, allow_infinity=True, width=32)))
def test_packed_floats_are_protobufs(values):
    assert wire.packed_floats(2, values) == ContactFlow(values=values.tolist()).SerializeToString()


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=253_402_300_799 * 10**9))  # Timestamp's range
def test_timestamps_are_protobufs(ns):
    stamp = Timestamp()
    stamp.FromNanoseconds(ns)
    assert wire.timestamp(ns) == stamp.SerializeToString()
    assert wire.length_delimited(1, wire.timestamp(ns)) == Log(timestamp=stamp).SerializeToString()


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=300))
def test_strings_are_protobufs(text):
    assert wire.string(3, text) + wire.string(4, "oc_drake") == Log(message=text, name="oc_drake").SerializeToString()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from(SPECIAL) | st.floats(), min_size=3, max_size=3))
def test_doubles_and_sub_messages_are_protobufs(p):
    keys = (wire.double_key(1), wire.double_key(2), wire.double_key(3))
    transform = FrameTransform()
    transform.translation.SetInParent()  # a set sub-message is written even when it holds only defaults
    transform.translation.x, transform.translation.y, transform.translation.z = p
    assert wire.length_delimited(4, wire.doubles(keys, p)) == transform.SerializeToString()
