"""What the tracker agent needs of a laser tracker: continuous measurement of one target.

The simulated tracker (`devices.tracker.sim_driver`) is one implementation; a driver for a
Leica tracker on emScon (thesis 7.2: asynchronous continuous measurement, events per
sample) or a FARO tracker implements the same protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from cell.protocol import TrackerMode, TrackerStatus
from cell.uncertainty import TrackerModel
from devices.agent import EventSink

__all__ = ["Reading", "TrackerDriver"]


@dataclass(frozen=True)
class Reading:
    """One sample of the selected target; a reading only when ``status`` is ``ok``.

    ``T_world_reflector`` (4×4) for a 6DOF tracker, ``position_m`` for a 3DOF one (and the
    position of the 6DOF pose too); ``reason`` says why a sample carries no reading.
    """

    t_s: float  # time.monotonic() of the measurement
    target: str
    status: TrackerStatus
    T_world_reflector: NDArray[np.float64] | None = None
    position_m: NDArray[np.float64] | None = None
    sigma_position_m: float | None = None
    sigma_rotation_rad: float | None = None
    reason: str = ""
    mode: TrackerMode | None = None
    """The reading's own mode when it differs from the tracker's: a ball prism (SMR) on a
    6DOF tracker is measured in 3DOF."""


class TrackerDriver(Protocol):
    """A laser tracker as the agent drives it. Errors are `devices.agent.DriverError`.

    ``open`` starts continuous measurement: ``on_reading`` is called from the driver's own
    thread for every sample, at ``rate_hz`` (100 Hz for the LTD800 in 6DOF, up to 512 Hz
    for the ION); it must return quickly. A sample that carries no reading says so in its
    status, so a break never looks like old data.
    """

    mode: TrackerMode
    rate_hz: float

    def open(
        self, on_reading: Callable[[Reading], None], on_event: EventSink | None = None
    ) -> None: ...

    def targets(self) -> tuple[str, ...]:
        """The reflectors or SMRs the tracker knows."""
        ...

    def select_target(self, target: str) -> None:
        """Turn the beam to another target (it must re-acquire it)."""
        ...

    def start(self) -> None:
        """Continuous measurement on (the default)."""
        ...

    def stop(self) -> None:
        """Continuous measurement off: samples say ``stopped`` until `start`."""
        ...

    def uncertainty(self) -> TrackerModel:
        """The tracker's stated measurement model: a real one's datasheet (`cell.uncertainty`
        has the LTD800's and the ION's), the simulated one's the model it samples."""
        ...

    def close(self) -> None: ...
