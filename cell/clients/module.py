"""The module proxy: a passive module's state (locked, docked)."""

from __future__ import annotations

from cell.clients.base import DeviceClient
from cell.protocol import ModuleState

__all__ = ["Module"]


class Module(DeviceClient[ModuleState]):
    """A hexapod or pogo stick agent. It takes no commands: the PLC's outputs brake it."""

    kind = "module"

    def state(self) -> ModuleState:
        """The latest state; raises `DeviceStalled` if it is older than its limit."""
        return self._latest_state()
