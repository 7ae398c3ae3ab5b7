"""The PLC agent: the process image, output requests through the interlocks, the e-stop key.

It publishes the `ProcessImage` whenever its bits change and ten times a second. An output
request (``set_outputs``) goes through the PLC's interlocks: a refusal answers
``reply_err`` with code ``interlock`` and the interlock's words (``unlock.hexapod-1:
refused: the robot's chuck is not on hexapod-1; dock it first``).

It owns the cell's e-stop key (``cell/<cell>/estop``): it is the only publisher, on every
change and once a second. The ``estop`` command raises or clears it (``cell estop``); the
safety chain's input raises it too. On an e-stop the PLC drops every output and every agent
stops its motion (`devices.agent.Agent.on_estop`).
"""

from __future__ import annotations

import threading
import time

from cell.bus import ESTOP, STREAM, Bus, CommandContext
from cell.protocol import (
    DeviceId,
    EStop,
    EStopRequest,
    OutputsApplied,
    ProcessImage,
    SetOutputs,
)
from devices.agent import Agent
from devices.plc.driver import PlcDriver, PlcImage

__all__ = ["ESTOP_PERIOD_S", "IMAGE_PERIOD_S", "PlcAgent"]

IMAGE_PERIOD_S = 0.1
"""The process image is published at least this often (10 Hz)."""
ESTOP_PERIOD_S = 1.0
"""The e-stop state is published at least this often, for late subscribers."""


class PlcAgent(Agent):
    kind = "plc"

    def __init__(self, bus: Bus, device: DeviceId, driver: PlcDriver) -> None:
        super().__init__(bus, device)
        self.driver = driver
        self._changed = threading.Event()
        self._publish_lock = threading.Lock()
        self._seq = 0
        self._last_bits: tuple[object, ...] | None = None
        self._last_image_t = -1e9
        self._estop: EStop | None = None
        self._last_estop_t = -1e9
        self._estop_source = str(device)

    def _open(self) -> None:
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self._estop_publisher = self.bus.publisher(self.keys.estop(), ESTOP)
        self.serve("set_outputs", self._set_outputs)
        self.serve("estop", self._estop_command)
        self.driver.open(self._changed.set, self.driver_event)
        self._publish(self.driver.image())
        self.thread(self._publish_loop, "image")

    def _close(self) -> None:
        self.driver.close()

    # -- publishing -------------------------------------------------------------------------
    def _publish_loop(self) -> None:
        while not self.stopping.is_set():
            self._changed.wait(IMAGE_PERIOD_S)
            self._changed.clear()
            self._publish(self.driver.image())

    def _publish(self, image: PlcImage, force_estop: bool = False) -> None:
        now = time.monotonic()
        with self._publish_lock:
            if image.bits() != self._last_bits or now - self._last_image_t >= IMAGE_PERIOD_S:
                self._last_bits, self._last_image_t = image.bits(), now
                self._publisher.put(
                    ProcessImage(
                        seq=self._seq,
                        t_s=image.t_s,
                        slaves=image.slaves,
                        working_counter=image.working_counter,
                        expected_working_counter=image.expected_working_counter,
                        inputs=image.inputs,
                        outputs=image.outputs,
                        estop=image.estop,
                    )
                )
                self._seq += 1
            estop = self._estop
            changed = estop is None or estop.active != image.estop
            if changed or force_estop or now - self._last_estop_t >= ESTOP_PERIOD_S:
                if changed and image.estop and not force_estop:
                    self._estop_source = str(self.device)  # raised by the PLC itself
                self._estop = EStop(
                    active=image.estop,
                    source=self._estop_source,
                    reason=image.estop_reason,
                    t_s=now,
                )
                self._last_estop_t = now
                self._estop_publisher.put(self._estop)

    # -- commands ---------------------------------------------------------------------------
    def _set_outputs(self, request: SetOutputs, context: CommandContext) -> OutputsApplied:
        cycle = self.driver.set_outputs(request.outputs)
        image = self.driver.image()
        self._publish(image)
        return OutputsApplied(outputs=image.outputs, cycle=cycle)

    def _estop_command(self, request: EStopRequest, context: CommandContext) -> EStop:
        with self._publish_lock:
            self._estop_source = request.source
        try:
            self.driver.estop(request.active, request.reason or f"raised by {request.source}")
        finally:
            self._publish(self.driver.image(), force_estop=True)
        action = "raised" if request.active else "cleared"
        self.event(f"e-stop {action} by {request.source}: {request.reason}", "warning", "estop")
        assert self._estop is not None
        return self._estop
