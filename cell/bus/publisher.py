"""Publishing: a declared publisher on one key that encodes messages."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import zenoh
from pydantic import BaseModel

from cell.bus.qos import Qos
from cell.protocol import encode

if TYPE_CHECKING:
    from cell.bus.session import Bus

__all__ = ["Publisher"]


class Publisher:
    """A declared zenoh publisher on one key that encodes messages."""

    def __init__(self, bus: Bus, key: str, qos: Qos) -> None:
        self.key = key
        self._publisher = bus.session.declare_publisher(
            key,
            congestion_control=qos.congestion_control,
            priority=qos.priority,
            express=qos.express,
        )

    def put(self, message: BaseModel) -> None:
        self._publisher.put(encode(message))

    @property
    def matched(self) -> bool:
        """Whether any subscriber matches the key now (zenoh's matching status)."""
        # zenoh 1.10's stub says bool; the property returns a MatchingStatus.
        status: zenoh.MatchingStatus = self._publisher.matching_status  # type: ignore[assignment]
        return status.matching

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._publisher.undeclare()
