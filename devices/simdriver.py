"""What every simulated driver shares: its model from a seed, its worker thread, open, close, reset.

A simulated driver (``devices/<kind>/sim_driver.py``) draws its model from the cell's seed,
publishes its truth under ``sim/**`` through its `SimLink`, and runs one worker thread (the
robot's ticks, the tracker's samples, the PLC's cycles, a module's brake) that calls the
agent back. ``reset`` redraws the model from a new seed while the agent keeps running. A
worker thread that dies reports a ``fault`` through the agent's `EventSink`, and the agent
exits (`devices.agent.driver_thread`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import ClassVar, Generic, TypeVar, cast

from cell.bus import Bus
from cell.celldesc import CellDescription
from cell.protocol import DeviceId
from devices.agent import EventSink, driver_thread
from devices.simlink import SimLink

__all__ = ["JOIN_S", "SimDriver"]

log = logging.getLogger(__name__)

JOIN_S = 2.0
"""How long `SimDriver.close` waits for the worker thread to end."""

U = TypeVar("U", bound=Callable[..., None])


def _ignore(*args: object) -> None:
    """The agent's callbacks before it opens the driver."""


class SimDriver(Generic[U]):
    """Base of the simulated drivers: the lifecycle, the lock, the stop event, the worker.

    ``U`` is the agent's update callback (a report, a reading, or that something changed).
    A subclass sets `worker` (the thread's name), builds its readers and publishers in
    ``__init__`` and then calls `_serve`; it implements `_build` (the model drawn from a
    seed), `_publish_truth` and `_run` (the worker's loop, which ends once ``_stopping``
    is set). Everything the worker and the commands share is guarded by ``_lock``. It also
    spells `open` with its protocol's parameter names, as an agent may pass them by name
    (tests/drivers/test_conformance.py checks them).
    """

    worker: ClassVar[str]

    def __init__(
        self,
        bus: Bus,
        device: DeviceId,
        cell: CellDescription,
        lock: threading.Lock | threading.RLock | None = None,
    ) -> None:
        self.cell = cell
        self.device = device
        self.link = SimLink(bus, device, cell.sim.seed)
        self._lock = lock if lock is not None else threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._on_update: U = cast(U, _ignore)
        self._on_event: EventSink = _ignore

    def _serve(self) -> None:
        """Draw the model from the cell's seed and answer ``reset`` (ends ``__init__``)."""
        self._build(self.cell.sim.seed)
        self.link.serve_reset(self.reset)

    # -- what a simulated driver implements -----------------------------------------------------
    def _build(self, seed: int) -> None:
        """Draw the model from ``seed``, in its start state."""
        raise NotImplementedError

    def _publish_truth(self, force: bool = False) -> None:
        """Publish the truth this agent owns (``force``: even if it has not changed)."""
        raise NotImplementedError

    def _run(self) -> None:
        """The worker's loop; return once ``_stopping`` is set."""
        raise NotImplementedError

    def _wake(self) -> None:
        """Wake the worker and whoever waits on it, so that they see ``_stopping``."""

    # -- the lifecycle ---------------------------------------------------------------------------
    def open(self, on_update: U, on_event: EventSink | None = None) -> None:
        """Declare the simulated device, publish its truth, start the worker."""
        self._on_update = on_update
        if on_event is not None:
            self._on_event = on_event
        self.link.declare()
        with self._lock:
            self._publish_truth(force=True)
        self._thread = driver_thread(self._run, f"{self.device} {self.worker}", self._on_event)

    def close(self) -> None:
        """Stop the worker and wait for it (at most `JOIN_S`)."""
        self._stopping.set()
        self._wake()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(JOIN_S)
            if thread.is_alive():
                log.warning(
                    "%s: the %s thread did not stop within %g s", self.device, self.worker, JOIN_S
                )

    def reset(self, seed: int) -> None:
        """A new cell from ``seed``: the model redrawn and its truth published at once."""
        with self._lock:
            self._build(seed)
            self._publish_truth(force=True)
