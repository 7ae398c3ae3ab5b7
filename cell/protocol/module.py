"""A passive fixture module's stream."""

from __future__ import annotations

from typing import Literal

from cell.protocol.messages import Name, StreamMessage

__all__ = ["ModuleState"]


class ModuleState(StreamMessage):
    """A passive fixture module (hexapod, pogo stick): docked to the robot, locked in place."""

    id: Name
    kind: Literal["hexapod", "pogo"]
    locked: bool
    docked: bool
