"""Protocol Buffers' wire format by hand, for the emulated ABB controller.

The emulator must not share the driver's message code (its generated module), so it
writes and reads EGM messages from the field numbers of ABB's ``egm.proto`` with this
small codec: a message is a list of (field number, value) pairs, a value an int
(varint), a float (64-bit double) or a nested message (length-delimited bytes).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable

Field = tuple[int, "int | float | bool | list[Field]"]


def _varint(n: int) -> bytes:
    out = bytearray()
    n &= (1 << 64) - 1
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def encode(fields: Iterable[Field]) -> bytes:
    out = bytearray()
    for number, value in fields:
        if isinstance(value, bool | int):
            out += _varint(number << 3 | 0) + _varint(int(value))
        elif isinstance(value, float):
            out += _varint(number << 3 | 1) + struct.pack("<d", value)
        else:
            body = encode(value)
            out += _varint(number << 3 | 2) + _varint(len(body)) + body
    return bytes(out)


def _read_varint(data: bytes, i: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        byte = data[i]
        i += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, i
        shift += 7


def decode(data: bytes) -> dict[int, list[int | float | bytes]]:
    """Field number → values (varints as int, doubles as float, the rest as bytes)."""
    out: dict[int, list[int | float | bytes]] = {}
    i = 0
    while i < len(data):
        key, i = _read_varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _read_varint(data, i)
        elif wire == 1:
            value = struct.unpack_from("<d", data, i)[0]
            i += 8
        elif wire == 2:
            length, i = _read_varint(data, i)
            value = data[i : i + length]
            i += length
        elif wire == 5:
            value = struct.unpack_from("<f", data, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(number, []).append(value)
    return out


def doubles(values: list[int | float | bytes]) -> list[float]:
    """A repeated double, packed (one bytes value) or not."""
    out: list[float] = []
    for v in values:
        if isinstance(v, bytes):
            out += [struct.unpack_from("<d", v, k)[0] for k in range(0, len(v), 8)]
        else:
            out.append(float(v))
    return out
