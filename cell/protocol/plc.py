"""The PLC's process image, its commands and the cell's e-stop."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from cell.protocol.messages import Message, Name, StreamMessage, Text

__all__ = ["EStop", "EStopRequest", "EtherCatState", "OutputsApplied", "ProcessImage", "SetOutputs"]

EtherCatState = Literal["INIT", "PREOP", "BOOT", "SAFEOP", "OP"]


class ProcessImage(StreamMessage):
    """The PLC's process image once per published cycle; ``seq`` is the cycle counter."""

    slaves: dict[Name, EtherCatState] = Field(
        default_factory=dict, max_length=256, description="EtherCAT slave name → state"
    )
    working_counter: int = Field(0, ge=0)
    expected_working_counter: int = Field(0, ge=0)
    inputs: dict[Name, bool] = Field(default_factory=dict, max_length=1024)
    outputs: dict[Name, bool] = Field(default_factory=dict, max_length=1024)
    estop: bool = False

    @property
    def bus_ok(self) -> bool:
        """All slaves in OP and the working counter as expected."""
        return self.working_counter == self.expected_working_counter and all(
            state == "OP" for state in self.slaves.values()
        )


class SetOutputs(Message):
    """Command ``set_outputs``: write named digital outputs; interlocks may refuse."""

    outputs: dict[Name, bool] = Field(min_length=1, max_length=256)


class OutputsApplied(Message):
    """The answer to ``set_outputs``: the outputs as written, and the cycle that wrote them."""

    outputs: dict[Name, bool] = Field(max_length=1024)
    cycle: int = Field(ge=0)


class EStop(Message):
    """Published on ``cell/<cell>/estop``: the PLC's latched e-stop and its heartbeat.

    The PLC agent owns the key: it publishes on every change and 20 times a second
    (`cell.safety.estop.HEARTBEAT_PERIOD_S`). A receiver treats the e-stop as active
    while this heartbeat is missing, and clears it only after a deliberate reset at the
    PLC, which ``resets`` counts (docs/safety.md).
    """

    active: bool
    source: Name = Field(description="who raised or reset it: plc/p1, controller/..., operator")
    reason: Text = ""
    t_s: float = Field(0.0, description="sender's clock, s")
    seq: int = Field(0, ge=0, description="the heartbeat's counter; restarts with the PLC agent")
    session: str = Field("", max_length=64, description="drawn by the PLC agent at each start")
    resets: int = Field(
        0, ge=0, description="deliberate local resets since the PLC agent started (1.4)"
    )


class EStopRequest(Message):
    """Command ``estop`` of the PLC: raise the cell's e-stop.

    Raising always succeeds and drops every output at once. ``active`` false, a clear
    over the bus, is refused (protocol 1.4): the e-stop is reset only at the PLC by its
    local operator (``cell estop --reset`` on the PLC's host), as ISO 13850 wants.
    """

    active: bool
    source: Name = Field("operator", description="who asks: operator, controller/..., ...")
    reason: Text = ""
