"""The wire format: header, encode and decode, the command deadline.

Every payload (samples, query requests, replies and reply_err payloads) is a 4-byte
header, ``b"cj"`` then the protocol major and minor version as one byte each, followed
by the message's pydantic JSON. The ``j`` names the body encoding, so a later switch of
encoding is detectable. A reader refuses a payload of another major version with a
message naming the sender's device and both versions, never a silent misread. Minor
versions only add fields with defaults: an older reader ignores fields it does not know
(``extra="ignore"``), a newer reader fills the defaults. A command's query carries its
deadline (seconds remaining, little-endian float64) as the zenoh attachment, so an agent
can stop work that nobody waits for any more. Why JSON, and the history of versions:
docs/bus.md.
"""

from __future__ import annotations

import math
import struct
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from cell.protocol.keys import describe_source

__all__ = [
    "HEADER_SIZE",
    "PROTOCOL_VERSION",
    "DecodeError",
    "ProtocolVersionError",
    "decode",
    "decode_deadline",
    "encode",
    "encode_deadline",
]

PROTOCOL_VERSION = (1, 5)
"""(major, minor) of the cell protocol that this build speaks."""

M = TypeVar("M", bound=BaseModel)

_HEADER = struct.Struct("<2sBB")
_FORMAT_JSON = b"cj"
_PREFIX = _HEADER.pack(_FORMAT_JSON, *PROTOCOL_VERSION)
_DEADLINE = struct.Struct("<d")
HEADER_SIZE = _HEADER.size
"""Bytes before the message body."""


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type; the text names the key."""


class ProtocolVersionError(DecodeError):
    """A payload from a sender that speaks another major version of the protocol."""

    def __init__(self, message: str, sender_version: tuple[int, int]) -> None:
        super().__init__(message)
        self.sender_version = sender_version


def encode(message: BaseModel) -> bytes:
    """Header plus the message's pydantic JSON (see the module docstring)."""
    return _PREFIX + message.__pydantic_serializer__.to_json(message)


def decode(
    payload: bytes | bytearray | memoryview,
    model: type[M],
    *,
    key: str = "",
    source: str | None = None,
    reader: str = "this process",
) -> M:
    """Decode one payload into ``model`` or raise `DecodeError` / `ProtocolVersionError`.

    ``key`` is where the payload came from, ``source`` who sent it (by default
    the device the key names), and ``reader`` names this side (``controller``,
    ``robot/r1``), so that the error says who must upgrade.
    """
    data = bytes(payload)
    if source is None:
        source = describe_source(key) if key else "the sender"
    where = f" on {key}" if key else ""
    if len(data) < _HEADER.size or data[:1] != b"c":
        raise DecodeError(
            f"{source} sent a payload{where} that is not a cell protocol message "
            f"(it has no 'c' header; first bytes {data[:8]!r})"
        )
    fmt, major, minor = _HEADER.unpack_from(data)
    ours_major, ours_minor = PROTOCOL_VERSION
    if major != ours_major:
        upgrade = reader if major > ours_major else source
        raise ProtocolVersionError(
            f"{source} speaks protocol {major}.{minor}, this {reader} speaks "
            f"{ours_major}.{ours_minor}{where}: upgrade {upgrade} so both sides run "
            "the same major version of the cell protocol",
            (major, minor),
        )
    if fmt != _FORMAT_JSON:
        raise DecodeError(
            f"{source} sent a payload{where} in encoding {fmt!r}; this {reader} reads only "
            f"{_FORMAT_JSON!r} (pydantic JSON)"
        )
    try:
        return model.model_validate_json(data[_HEADER.size :])
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(message)'}: {e['msg']}" for e in exc.errors()
        )
        raise DecodeError(
            f"{source} sent a payload{where} that is not a valid {model.__name__}: {problems}"
        ) from exc


def encode_deadline(timeout_s: float) -> bytes:
    """The query attachment: seconds the querier still waits (little-endian float64)."""
    return _DEADLINE.pack(timeout_s)


def decode_deadline(attachment: bytes | None) -> float | None:
    """Seconds remaining from a query attachment, or None when there is none."""
    if attachment is None or len(attachment) != _DEADLINE.size:
        return None
    (value,) = _DEADLINE.unpack(attachment)
    return value if math.isfinite(value) else None
