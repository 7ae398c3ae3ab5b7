"""The PLC proxy: the process image, outputs through the interlocks, the cell's e-stop.

The e-stop is followed as every agent follows it (`cell.safety.estop.EStopView`): active
while the PLC's heartbeat is missing, on undecodable data and on a flood, cleared only
after a reset at the PLC. A bus client may raise it; none may clear it.
"""

from __future__ import annotations

import threading
import time

from cell.bus import DeadlineError, QueueOverflowError
from cell.clients.base import DeviceClient
from cell.clients.errors import DeviceDeadline
from cell.protocol import EStop, EStopRequest, OutputsApplied, ProcessImage, SetOutputs
from cell.safety.estop import EStopStatus, EStopView

__all__ = ["Plc"]


class Plc(DeviceClient[ProcessImage]):
    """The cell's PLC agent. A refused output is `DeviceRefused` with code ``interlock``
    and the interlock's words as its reason."""

    kind = "plc"

    def subscribe(self) -> None:
        first = self._watch is None
        super().subscribe()
        if first:
            self._estop_view = EStopView(time.monotonic())
            self._estop_lock = threading.Lock()
            self._estop_queue = self.bus.queue(
                self.bus.keys.estop(), EStop, capacity=256, on_drop=self._estop_dropped
            )

    def close(self) -> None:
        super().close()
        if self._watch is not None:
            self._estop_queue.close()

    def _estop_dropped(self, reason: str, detail: str) -> None:
        self._estop_view.undecodable(time.monotonic(), f"{reason}: {detail[:200]}")

    def image(self) -> ProcessImage:
        """The latest process image; raises `DeviceStalled` if it is older than its limit."""
        return self._latest_state()

    def set_outputs(self, timeout_s: float = 5.0, **outputs: bool) -> OutputsApplied:
        """Write named outputs, all or none: ``set_outputs(**{"unlock.hexapod-1": True})``."""
        reply = self._call("set_outputs", SetOutputs(outputs=outputs), timeout_s)
        assert isinstance(reply, OutputsApplied)
        return reply

    def clamp_chuck(self) -> None:
        """De-energise the chuck: it clamps (spring-closed)."""
        self.set_outputs(chuck_release=False)

    def release_chuck(self) -> None:
        """Energise the chuck: it opens (refused while a docked module is unlocked)."""
        self.set_outputs(chuck_release=True)

    def lock(self, module_id: str) -> None:
        self.set_outputs(**{f"unlock.{module_id}": False})

    def unlock(self, module_id: str) -> None:
        """Release a module's brake (refused unless the chuck is clamped on it)."""
        self.set_outputs(**{f"unlock.{module_id}": True})

    def spindle(self, on: bool) -> None:
        self.set_outputs(spindle_on=on)

    def feed(self, on: bool) -> None:
        """Drill feed (refused without the spindle up to speed and pre-pressure)."""
        self.set_outputs(drill_feed=on)

    def wait_input(self, name: str, value: bool, timeout_s: float) -> ProcessImage:
        """The first image (from now on, or the current one) in which input ``name`` is ``value``.

        Raises `KeyError` for an input the PLC does not have, `DeviceDeadline` on timeout.
        """
        image = self._latest_state()
        if name not in image.inputs:
            known = ", ".join(image.inputs)
            raise KeyError(f"{self.name} has no input {name!r}; inputs: {known}")
        deadline = time.monotonic() + timeout_s
        while image.inputs.get(name) is not value:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceDeadline(
                    self.name,
                    "deadline",
                    f"input {name} did not become {value} within {timeout_s:g} s "
                    f"(it is {image.inputs.get(name)})",
                )
            assert self._state is not None
            try:
                image = self._state.wait_newer(image.seq, remaining)
            except DeadlineError:
                self._raise_if_gone()
        return image

    def estop_status(self) -> EStopStatus:
        """The cell's e-stop as this client sees it now (`cell.safety.estop`)."""
        with self._estop_lock:
            view = self._estop_view
            while True:
                try:
                    message = self._estop_queue.get_nowait()
                except QueueOverflowError as exc:
                    view.overflow(time.monotonic(), exc.dropped)
                    continue
                if message is None:
                    break
                view.message(message, time.monotonic())
            return view.status(time.monotonic())

    def estop(self) -> EStop | None:
        """The latest valid message on ``cell/<cell>/estop`` (None before any); whether the
        e-stop counts as active is `estop_status`."""
        self.estop_status()
        return self._estop_view.last

    def wait_estop_known(self, timeout_s: float) -> EStopStatus:
        """The e-stop once the PLC's heartbeat has said what it is (or after ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.estop_status()
            if status.cause not in ("heartbeat", "unconfirmed") or time.monotonic() > deadline:
                return status
            time.sleep(0.02)

    def raise_estop(self, reason: str, source: str = "controller", timeout_s: float = 5.0) -> EStop:
        """Raise the cell's e-stop: the PLC drops every output, every agent stops motion.

        Only the PLC's local operator resets it (``cell estop --reset`` on its host)."""
        request = EStopRequest(active=True, source=source, reason=reason)
        reply = self._call("estop", request, timeout_s)
        assert isinstance(reply, EStop)
        return reply
