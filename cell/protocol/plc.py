"""The PLC's process image, its commands and the cell's e-stop."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from cell.protocol.messages import Message, StreamMessage

__all__ = ["EStop", "EStopRequest", "EtherCatState", "OutputsApplied", "ProcessImage", "SetOutputs"]

EtherCatState = Literal["INIT", "PREOP", "BOOT", "SAFEOP", "OP"]


class ProcessImage(StreamMessage):
    """The PLC's process image once per published cycle; ``seq`` is the cycle counter."""

    slaves: dict[str, EtherCatState] = Field(
        default_factory=dict, description="EtherCAT slave name → state machine state"
    )
    working_counter: int = Field(0, ge=0)
    expected_working_counter: int = Field(0, ge=0)
    inputs: dict[str, bool] = Field(default_factory=dict)
    outputs: dict[str, bool] = Field(default_factory=dict)
    estop: bool = False

    @property
    def bus_ok(self) -> bool:
        """All slaves in OP and the working counter as expected."""
        return self.working_counter == self.expected_working_counter and all(
            state == "OP" for state in self.slaves.values()
        )


class SetOutputs(Message):
    """Command ``set_outputs``: write named digital outputs; interlocks may refuse."""

    outputs: dict[str, bool] = Field(min_length=1)


class OutputsApplied(Message):
    """The answer to ``set_outputs``: the outputs as written, and the cycle that wrote them."""

    outputs: dict[str, bool]
    cycle: int = Field(ge=0)


class EStop(Message):
    """Published on ``cell/<cell>/estop``: active, by whom, and why.

    The PLC agent owns the key: it publishes on every change and once a second, so
    that a late subscriber learns the state within a second.
    """

    active: bool
    source: str = Field(description="who raised or cleared it: plc/p1, controller/main, operator")
    reason: str = ""
    t_s: float = Field(0.0, description="sender's clock, s")


class EStopRequest(Message):
    """Command ``estop`` of the PLC: raise or clear the cell's e-stop.

    Raising always succeeds and drops every output at once; clearing energises nothing
    (outputs must be requested again) and is refused while the safety chain is open.
    """

    active: bool
    source: str = Field("operator", description="who asks: operator, controller/main, ...")
    reason: str = ""
