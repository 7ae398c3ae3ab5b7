"""The PLC agent: the process image, output requests through the interlocks, the e-stop.

It publishes the `ProcessImage` whenever its bits change and ten times a second. An output
request (``set_outputs``) goes through the PLC's interlocks: a refusal answers
``reply_err`` with code ``interlock`` and the interlock's words (``unlock.hexapod-1:
refused: the robot's chuck is not on hexapod-1; dock it first``).

It owns the cell's e-stop key (``cell/<cell>/estop``): the only publisher, on every change
and 20 times a second, a heartbeat that every receiver checks (`cell.safety.estop`). The
e-stop is latched (ISO 13850):

- it is raised by the safety chain's input, by the ``estop`` command (anyone may raise it),
  and at start: a PLC agent starts latched, since a restart is not a reset;
- it is reset only by a deliberate action of the local operator: the panel on the PLC's
  host (`cell.safety.panel`, ``cell estop --reset``), never by a bus client. A reset
  energises nothing: outputs must be requested again, and motions commanded again.

On an e-stop the PLC drops every output and every agent stops its motion.
"""

from __future__ import annotations

import secrets
import threading
import time
from pathlib import Path

from cell.bus import ESTOP, STREAM, Bus, CommandContext
from cell.protocol import (
    DeviceId,
    ErrorCode,
    EStop,
    EStopRequest,
    OutputsApplied,
    ProcessImage,
    SetOutputs,
)
from cell.safety.estop import HEARTBEAT_PERIOD_S
from cell.safety.panel import Panel
from devices.agent import Agent, DriverError
from devices.plc.driver import PlcDriver, PlcImage

__all__ = ["ESTOP_PERIOD_S", "IMAGE_PERIOD_S", "STARTED_LATCHED", "PlcAgent"]

IMAGE_PERIOD_S = 0.05
"""The process image is published at least this often (20 Hz): it is also the PLC's
heartbeat to the controller."""
ESTOP_PERIOD_S = HEARTBEAT_PERIOD_S
"""The e-stop is published at least this often: the heartbeat receivers check."""
STARTED_LATCHED = (
    "the PLC agent started: reset the e-stop at the PLC (`cell estop --reset` on its host) "
    "before the cell may move"
)


class PlcAgent(Agent):
    kind = "plc"

    def __init__(
        self, bus: Bus, device: DeviceId, driver: PlcDriver, panel: Path | None = None
    ) -> None:
        super().__init__(bus, device)
        self.driver = driver
        self.panel_path = panel
        self._panel: Panel | None = None
        self._changed = threading.Event()
        self._publish_lock = threading.RLock()
        self._seq = 0
        self._last_bits: tuple[object, ...] | None = None
        self._last_image_t = -1e9
        self._estop: EStop | None = None
        self._estop_seq = 0
        self._last_estop_t = -1e9
        self._estop_source = str(device)
        self._session = secrets.token_hex(8)
        self._resets = 0

    def _open(self) -> None:
        if self.panel_path is not None:
            self._panel = Panel(self.panel_path, self._panel_reset)
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self._estop_publisher = self.bus.publisher(self.keys.estop(), ESTOP)
        self.serve("set_outputs", self._set_outputs)
        self.serve("estop", self._estop_command)
        self.driver.open(self._changed.set, self.driver_event)
        self.driver.estop(True, STARTED_LATCHED)  # a restart is not a reset
        self._publish(self.driver.image(), force_estop=True)
        self.thread(self._publish_loop, "image")
        if self._panel is not None:
            self.thread(self._panel.serve, "panel")

    def _follow(self) -> None:
        """The PLC owns the e-stop: it follows nobody's."""

    def _close(self) -> None:
        if self._panel is not None:
            self._panel.close()
        self.driver.close()

    @property
    def estop_active(self) -> bool:
        return self.driver.image().estop

    # -- publishing -------------------------------------------------------------------------
    def _publish_loop(self) -> None:
        while not self.stopping.is_set():
            self._changed.wait(min(IMAGE_PERIOD_S, ESTOP_PERIOD_S))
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
                    # the safety chain opened: latched, so that its closing is no reset
                    self.driver.estop(True, image.estop_reason)
                self._estop = EStop(
                    active=image.estop,
                    source=self._estop_source,
                    reason=image.estop_reason[:1000],
                    t_s=now,
                    seq=self._estop_seq,
                    session=self._session,
                    resets=self._resets,
                )
                self._estop_seq += 1
                self._last_estop_t = now
                self._estop_publisher.put(self._estop)

    # -- commands ---------------------------------------------------------------------------
    def _set_outputs(self, request: SetOutputs, context: CommandContext) -> OutputsApplied:
        cycle = self.driver.set_outputs(request.outputs)
        image = self.driver.image()
        self._publish(image)
        return OutputsApplied(outputs=image.outputs, cycle=cycle)

    def _estop_command(self, request: EStopRequest, context: CommandContext) -> EStop:
        if not request.active:
            raise DriverError(
                ErrorCode.ESTOP,
                f"{request.source} may not clear the e-stop over the bus: it is reset only at "
                "the PLC, by its local operator (`cell estop --reset` on the PLC's host)",
            )
        with self._publish_lock:
            self._estop_source = request.source
            try:
                self.driver.estop(True, request.reason or f"raised by {request.source}")
            finally:
                self._publish(self.driver.image(), force_estop=True)
            estop = self._estop
        self.event(f"e-stop raised by {request.source}: {request.reason}", "warning", "estop")
        assert estop is not None
        return estop

    # -- the local panel --------------------------------------------------------------------
    def panel_reset(self, who: str) -> str:
        """The local operator's deliberate reset (the panel's button); raises `ValueError`
        with the reason when the PLC refuses it (the safety chain is still open)."""
        with self._publish_lock:
            if not self.driver.image().estop:
                return "the e-stop is not active; nothing to reset"
            try:
                self.driver.estop(False, "")
            except DriverError as exc:
                raise ValueError(exc.reason) from None
            self._resets += 1
            self._estop_source = who
            self._publish(self.driver.image(), force_estop=True)
        self.event(f"e-stop reset at the PLC by {who}", "warning", "estop")
        return "e-stop reset; outputs stay off and motions stay stopped until commanded again"

    def _panel_reset(self, who: str) -> str:
        return self.panel_reset(who)
