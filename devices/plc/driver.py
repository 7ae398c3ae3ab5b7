"""What the PLC agent needs of a PLC: its process image, output requests, the e-stop.

The simulated EtherCAT master (`devices.plc.sim_driver`) is one implementation; a driver
for a Beckhoff PLC over ADS (seed 004 sec. 3: the PLC as EtherCAT master, the tracker and
robot as slaves) implements the same protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

from devices.agent import EventSink

__all__ = ["PlcDriver", "PlcImage"]


@dataclass(frozen=True)
class PlcImage:
    """The PLC's process image: slave states, working counter, the I/O bits, the e-stop."""

    cycle: int
    t_s: float
    slaves: dict[str, str]  # AL state names: INIT, PREOP, BOOT, SAFEOP, OP
    working_counter: int
    expected_working_counter: int
    inputs: dict[str, bool]
    outputs: dict[str, bool]
    estop: bool
    estop_reason: str = ""
    faults: tuple[str, ...] = ()

    def bits(self) -> tuple[object, ...]:
        """Everything but the clock: what makes an image worth publishing again."""
        return (
            self.slaves,
            self.working_counter,
            self.expected_working_counter,
            self.inputs,
            self.outputs,
            self.estop,
            self.estop_reason,
        )


class PlcDriver(Protocol):
    """A PLC as the agent drives it. Errors are `devices.agent.DriverError`.

    ``on_change`` is called from the driver's own thread when the image's bits may have
    changed; it must return quickly.
    """

    def open(self, on_change: Callable[[], None], on_event: EventSink | None = None) -> None: ...

    def image(self) -> PlcImage: ...

    def set_outputs(self, outputs: Mapping[str, bool]) -> int:
        """Write outputs, all or none, and return the cycle that wrote them.

        Raises `DriverError` ``interlock`` with the interlock's reason, ``estop``, or
        ``bad_request`` for an output the PLC does not have.
        """
        ...

    def estop(self, active: bool, reason: str) -> None:
        """Latch (drops every output) or release the e-stop; releasing energises nothing."""
        ...

    def close(self) -> None: ...
