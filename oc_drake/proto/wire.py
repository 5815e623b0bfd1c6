"""A proto3 wire-format encoder for the few field kinds a run log writes, in protobuf's canonical form.

`RunLogWriter` encodes its messages with these instead of building protobuf message objects:
a 539-value packed field is one ``numpy`` ``tobytes`` here, where protobuf's Python API converts
value by value (about 150 us for the contact flow). The bytes are what protobuf's own
``SerializeToString`` writes for the same message (fields in number order, a scalar field left out
when it holds its default: a double whose bits are all zero, so ``-0.0`` is written, an empty
string, ``False``, ``0``; an empty packed field left out; a sub-message written whenever it is set).

Each function returns the bytes of one field: key, then payload.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

_VARINT, _FIXED64, _LEN = 0, 1, 2
_DOUBLE = struct.Struct("<d")
_ZERO_DOUBLE = bytes(8)
_ONE_BYTE = tuple(bytes((n,)) for n in range(128))


def varint(value: int) -> bytes:
    """``value`` as a base-128 varint; a negative value as its 64-bit two's complement (ten bytes), as int64 fields."""
    if 0 <= value < 128:
        return _ONE_BYTE[value]
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def key(number: int, wire_type: int) -> bytes:
    """A field's key: its number and wire type."""
    return varint((number << 3) | wire_type)


def double_key(number: int) -> bytes:
    """The key of a ``double`` field (wire type fixed64)."""
    return key(number, _FIXED64)


def double(number: int, value: float) -> bytes:
    """A ``double`` field; ``b""`` for +0.0 (its bits are the default's)."""
    data = _DOUBLE.pack(value)
    return b"" if data == _ZERO_DOUBLE else key(number, _FIXED64) + data


def doubles(keys: tuple[bytes, ...], values: list[float]) -> bytes:
    """Consecutive ``double`` fields, ``keys[i]`` (from `double_key`) holding ``values[i]``; +0.0 left out."""
    out = b""
    for k, v in zip(keys, values, strict=True):
        data = _DOUBLE.pack(v)
        if data != _ZERO_DOUBLE:
            out += k + data
    return out


def integer(number: int, value: int) -> bytes:
    """A varint field (``int32``, ``int64``, ``uint32``, ``bool``, an enum); ``b""`` for 0."""
    return key(number, _VARINT) + varint(value) if value else b""


def length_delimited(number: int, payload: bytes) -> bytes:
    """A length-delimited field (a sub-message, bytes, a string, a packed field), written even when empty."""
    return key(number, _LEN) + varint(len(payload)) + payload


def string(number: int, text: str) -> bytes:
    """A ``string`` field (UTF-8); ``b""`` for the empty string."""
    return length_delimited(number, text.encode()) if text else b""


def packed_doubles(number: int, values: NDArray[np.float64]) -> bytes:
    """A packed ``repeated double`` field of ``values`` (any shape, flattened in C order); ``b""`` when empty."""
    if values.size == 0:
        return b""
    return length_delimited(number, np.ascontiguousarray(values, dtype="<f8").tobytes())


def packed_floats(number: int, values: NDArray[np.float32]) -> bytes:
    """A packed ``repeated float`` field of float32 ``values`` (flattened in C order); ``b""`` when empty."""
    if values.size == 0:
        return b""
    return length_delimited(number, np.ascontiguousarray(values, dtype="<f4").tobytes())


def timestamp(ns: int) -> bytes:
    """The body of a ``google.protobuf.Timestamp`` of ``ns`` nanoseconds since 0 (seconds, then nanos in [0, 1e9))."""
    seconds, nanos = divmod(ns, 1_000_000_000)
    return integer(1, seconds) + integer(2, nanos)


__all__ = [
    "double",
    "double_key",
    "doubles",
    "integer",
    "key",
    "length_delimited",
    "packed_doubles",
    "packed_floats",
    "string",
    "timestamp",
    "varint",
]
