"""The cell's agents in this process, each on its own session, through an in-process router.

Every agent runs as it would in its own process (its own session, its sim driver); `stop`
closes an agent and its session, so that its liveliness token vanishes as when the process
is killed, and `start` brings it back. The controller side uses `cell.clients` on a
session of its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from cell.bus import Bus, deploy_config, free_endpoint, open_session
from cell.celldesc import CellDescription, load_cell
from cell.launcher import cell_devices
from cell.protocol import DeviceId
from devices.agent import Agent
from devices.process import build_agent

__all__ = ["InProcessCell", "wait_until"]


def wait_until(condition: Callable[[], object], timeout_s: float = 10.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        time.sleep(0.01)


class InProcessCell:
    """A router and every agent of ``cell`` in this process; a context manager."""

    def __init__(self, cell: CellDescription | None = None) -> None:
        self.cell = cell or load_cell()
        self.endpoint = free_endpoint()
        self.agents: dict[str, Agent] = {}
        self._buses: dict[str, Bus] = {}
        self._router: Bus | None = None

    def __enter__(self) -> InProcessCell:
        self._router = open_session(
            name="router", mode="router", listen=[self.endpoint], multicast_scouting=False
        )
        try:
            for device in cell_devices(self.cell):
                self.start(str(device))
            self.reset_estop()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def session(self, name: str, role: str = "controller") -> Bus:
        """A session of its own on the cell's router (close it, or use it in ``with``)."""
        return open_session(
            deploy_config(role), cell_id=self.cell.id, name=name, connect=[self.endpoint]
        )

    def start(self, name: str) -> Agent:
        device = DeviceId.parse(name)
        bus = self.session(name, device.kind)
        try:
            agent = build_agent(bus, device.kind, device.id, self.cell, "sim")
            agent.start()
        except BaseException:
            bus.close()
            raise
        self._buses[name], self.agents[name] = bus, agent
        return agent

    def stop(self, name: str) -> None:
        """Close the agent and its session: its token vanishes, as when it is killed."""
        agent, bus = self.agents.pop(name), self._buses.pop(name)
        try:
            agent.close()
        finally:
            bus.close()

    def restart(self, name: str) -> Agent:
        if name in self.agents:
            self.stop(name)
        return self.start(name)

    def reset_estop(self) -> None:
        """The PLC's operator resets the e-stop at its panel (a local action, not the bus)."""
        plc = self.agents.get(f"plc/{self.cell.plc.id}")
        reset = getattr(plc, "panel_reset", None)
        if reset is not None:
            reset("test operator")

    def close(self) -> None:
        for name in list(self.agents):
            self.stop(name)
        if self._router is not None:
            self._router.close()
            self._router = None
