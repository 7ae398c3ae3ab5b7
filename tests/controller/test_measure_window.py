"""`cell.controller.measure`'s window against a scripted tracker: what is waited for, what
is a fault."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from cell.clients import BeamBroken
from cell.controller.errors import MeasurementError
from cell.controller.measure import measure_point
from cell.protocol.tracker import TrackerMeasurement


@dataclass
class ScriptedTracker:
    """Answers ``measure`` from a script: an exception to raise, or a measurement."""

    script: list[BaseException | TrackerMeasurement]
    latest_status: str = "ok"
    waits: int = 0

    def latest(self) -> Any:
        return SimpleNamespace(status=self.latest_status)

    def measure(self, **_: float) -> TrackerMeasurement:
        step = self.script.pop(0)
        if isinstance(step, BaseException):
            raise step
        return step

    def wait_ok(self, timeout_s: float) -> None:
        self.waits += 1


@dataclass
class Context:
    tracker: ScriptedTracker
    faults: list[BaseException] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    t_s: float = 0.0

    def __post_init__(self) -> None:
        self.clients = SimpleNamespace(tracker=self.tracker)
        self.settings = SimpleNamespace(device_timeout_s=2.0, reacquire_timeout_s=10.0)
        self.clock = SimpleNamespace(now=lambda: self.t_s)

    def sleep(self, s: float) -> None:
        self.t_s += s

    def check(self) -> None:
        pass

    def fault(self, exc: BaseException, task_index: int) -> None:
        self.faults.append(exc)

    def note(self, text: str, task_index: int, level: str = "info") -> None:
        self.notes.append(text)


BALL = TrackerMeasurement(
    target="smr", mode="3dof", n=50, position_m=(1.0, 2.0, 3.0), std_position_m=5e-6
)
LOCKING = BeamBroken("tracker/t1", "acquiring", "measure: no ok sample (acquiring)")


def test_a_lock_that_began_after_the_latest_sample_is_waited_for_not_a_fault() -> None:
    """The latest sample said ok (it was older than the ball's move); the window then found
    the tracker re-locking. That is waited for once, as a note, and measured again."""
    context = Context(ScriptedTracker([LOCKING, BALL]))
    point = measure_point(cast(Any, context), 1, settle_s=0.2, window_s=0.5)
    assert context.faults == []
    assert context.tracker.waits == 1
    assert any("acquiring the reflector" in text for text in context.notes)
    assert point.beam_breaks == 0
    np.testing.assert_allclose(point.position_m, [1.0, 2.0, 3.0])


def test_a_tracker_that_keeps_locking_is_a_fault_after_the_one_wait() -> None:
    broken = BeamBroken("tracker/t1", "beam_broken", "measure: no ok sample (beam_broken)")
    context = Context(ScriptedTracker([LOCKING, LOCKING, broken, broken, broken]))
    with pytest.raises(MeasurementError, match="the beam broke 4 times"):
        measure_point(cast(Any, context), 1, settle_s=0.2, window_s=0.5)
    assert [getattr(f, "code", None) for f in context.faults] == ["acquiring"] + ["beam_broken"] * 3


def test_a_broken_beam_is_a_fault_and_is_waited_for() -> None:
    broken = BeamBroken("tracker/t1", "beam_broken", "measure: no ok sample (beam_broken)")
    context = Context(ScriptedTracker([broken, BALL]))
    point = measure_point(cast(Any, context), 1, settle_s=0.2, window_s=0.5)
    assert len(context.faults) == 1
    assert point.beam_breaks == 1
