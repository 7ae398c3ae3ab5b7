"""The lifecycle every simulated driver shares (`devices.simdriver.SimDriver`)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator

import pytest

from cell import bus as cb
from cell.celldesc import load_cell
from cell.protocol import DeviceId
from devices.simdriver import SimDriver

PLAIN = {"multicast_scouting": False, "lease_s": 1.0}


class Counter(SimDriver[Callable[[int], None]]):
    """A driver whose model is a counter that its worker advances and reports."""

    worker = "counter"

    def __init__(self, bus: cb.Bus, fail_at: int | None = None) -> None:
        super().__init__(bus, DeviceId("module", "m1"), load_cell())
        self.fail_at = fail_at
        self.published: list[tuple[int, bool]] = []
        self._serve()

    def _build(self, seed: int) -> None:
        self.seed, self.count = seed, 0

    def _publish_truth(self, force: bool = False) -> None:
        self.published.append((self.seed, force))

    def _run(self) -> None:
        while not self._stopping.wait(0.001):
            with self._lock:
                self.count += 1
                if self.count == self.fail_at:
                    raise RuntimeError("the model broke")
                count = self.count
            self._on_update(count)


@pytest.fixture
def bus() -> Iterator[cb.Bus]:
    with cb.open_session(name="module/m1", mode="peer", listen=[cb.free_endpoint()], **PLAIN) as b:
        yield b


def test_open_publishes_the_truth_and_starts_the_worker_close_stops_it(bus: cb.Bus) -> None:
    driver = Counter(bus)
    seen = threading.Event()
    driver.open(lambda count: seen.set())
    assert driver.published[0] == (driver.cell.sim.seed, True)
    assert seen.wait(5.0)
    driver.close()
    assert driver._thread is not None
    assert not driver._thread.is_alive()
    assert driver._thread.name == "module/m1 counter"


def test_reset_redraws_the_model_from_the_new_seed_and_publishes_it(bus: cb.Bus) -> None:
    driver = Counter(bus)
    driver.open(lambda count: None)
    try:
        driver.reset(7)
        assert (driver.seed, driver.count) == (7, 0)
        assert driver.published[-1] == (7, True)
    finally:
        driver.close()


def test_a_worker_that_dies_reports_a_fault(bus: cb.Bus) -> None:
    driver = Counter(bus, fail_at=3)
    events: list[tuple[str, str]] = []
    failed = threading.Event()

    def on_event(level: str, text: str) -> None:
        events.append((level, text))
        failed.set()

    driver.open(lambda count: None, on_event)
    assert failed.wait(5.0)
    driver.close()
    # the reason stays in the agent's log: no exception text goes onto the bus
    assert events == [("fault", "module/m1 counter failed (see the agent's log)")]
