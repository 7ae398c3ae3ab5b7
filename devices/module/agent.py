"""The module agent: a passive module's `ModuleState` (locked, docked) on change and at 20 Hz.

A module takes no commands: its brake is the PLC's ``unlock.<id>`` output and the robot
docks on it (thesis 2.3). The agent tells the controller and the dashboard its state.
"""

from __future__ import annotations

import threading
import time

from cell.bus import STREAM, Bus
from cell.protocol import DeviceId, ModuleState
from devices.agent import Agent
from devices.module.driver import ModuleDriver

__all__ = ["STATE_PERIOD_S", "ModuleAgent"]

STATE_PERIOD_S = 0.05
"""The module's state is published at least this often (20 Hz): often enough that the
controller finds a frozen module agent within `cell.clients.base.MOTION_STALE_S`."""


class ModuleAgent(Agent):
    kind = "module"

    def __init__(self, bus: Bus, device: DeviceId, driver: ModuleDriver) -> None:
        super().__init__(bus, device)
        self.driver = driver
        self._changed = threading.Event()
        self._seq = 0

    def _open(self) -> None:
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self.driver.open(self._changed.set, self.driver_event)
        self._publish()
        self.thread(self._publish_loop, "state")

    def _close(self) -> None:
        self.driver.close()

    def _publish_loop(self) -> None:
        while not self.stopping.is_set():
            self._changed.wait(STATE_PERIOD_S)
            self._changed.clear()
            self._publish()

    def _publish(self) -> None:
        status = self.driver.status()
        self._publisher.put(
            ModuleState(
                seq=self._seq,
                t_s=time.monotonic(),
                id=self.device.id,
                kind=self.driver.kind,
                locked=status.locked,
                docked=status.docked,
            )
        )
        self._seq += 1
