"""What the module agent needs of a passive fixture module: its brake and docking sensors.

A module has no drives (thesis 2.3): the PLC's output releases its brake, the robot's chuck
docks on its Capto and drags it. The simulated module (`devices.module.sim_driver`) is one
implementation; in a plant the same two sensors come from the module's own I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from devices.agent import EventSink

__all__ = ["ModuleDriver", "ModuleStatus"]


@dataclass(frozen=True)
class ModuleStatus:
    locked: bool  # the brake is engaged
    docked: bool  # the robot's chuck is clamped on the module's Capto


class ModuleDriver(Protocol):
    """A module as the agent reads it; ``on_change`` is called when the status may differ."""

    kind: Literal["hexapod", "pogo"]

    def open(self, on_change: Callable[[], None], on_event: EventSink | None = None) -> None: ...

    def status(self) -> ModuleStatus: ...

    def close(self) -> None: ...
