"""Round-trip times of the robot controller's interface, as measured in thesis tables 5.2-5.4.

The S4Cplus controller, not the network, is the bottleneck (thesis 5.1.3): a
WebWare variable read takes 9.1 ms on average, a write 4.8 ms, and reading the
current position, which makes the controller compute, 24.7 ms. This is part
of the robot model; the robot agent waits this long before it answers.

Each table gives a mean, a minimum, a maximum and where most values lie. The
model is a gamma distribution shifted to the minimum and truncated at the
maximum, with its scale solved so that the truncated mean is the table's mean;
the shape sets how tightly values gather in the "most values" range (checked
in tests/sim/test_latency.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import gammainc
from scipy.stats import gamma

__all__ = [
    "WEBWARE_READ_POSITION",
    "WEBWARE_READ_VARIABLE",
    "WEBWARE_WRITE_VARIABLE",
    "ControllerLatency",
    "LatencySpec",
]

_QUANTILES = 4097  # inverse-CDF table resolution


@dataclass(frozen=True)
class LatencySpec:
    """One measured round trip: the table's mean, range and 'most values' band, in s."""

    name: str
    source: str
    mean_s: float
    min_s: float
    max_s: float
    most_low_s: float
    most_high_s: float
    shape: float

    def __post_init__(self) -> None:
        if not self.min_s <= self.mean_s <= self.max_s:
            raise ValueError(f"{self.name}: the mean must lie within [min, max]")
        if self.shape <= 0.0:
            raise ValueError(f"{self.name}: the gamma shape must be > 0")


WEBWARE_READ_VARIABLE = LatencySpec(
    "WebWare variable read", "thesis table 5.2", 9.1e-3, 0.0, 58.6e-3, 0.0, 12e-3, shape=1.5
)
WEBWARE_WRITE_VARIABLE = LatencySpec(
    "WebWare variable write", "thesis table 5.3", 4.8e-3, 0.0, 11.7e-3, 0.0, 12e-3, shape=3.0
)
WEBWARE_READ_POSITION = LatencySpec(
    "WebWare current-position read",
    "thesis table 5.4",
    24.7e-3,
    7.8e-3,
    50.8e-3,
    20e-3,
    30e-3,
    shape=8.0,
)


def _truncated_mean(spec: LatencySpec, scale: float) -> float:
    """Mean of min + Gamma(k, scale) given that it is ≤ max."""
    k, x = spec.shape, (spec.max_s - spec.min_s) / scale
    return spec.min_s + scale * k * float(gammainc(k + 1.0, x) / gammainc(k, x))


def _inverse_cdf(spec: LatencySpec) -> NDArray[np.float64]:
    span = spec.max_s - spec.min_s
    target = spec.mean_s

    def mismatch(scale: float) -> float:
        return _truncated_mean(spec, scale) - target

    scale = brentq(mismatch, span * 1e-6, span * 1e3, xtol=1e-15)
    dist = gamma(spec.shape, loc=spec.min_s, scale=scale)
    top = dist.cdf(spec.max_s)
    table = dist.ppf(np.linspace(0.0, top, _QUANTILES))
    table[-1] = spec.max_s
    return np.asarray(table, dtype=float)


class ControllerLatency:
    """Seeded sampler of the controller's round-trip times (seconds)."""

    def __init__(self, rng: np.random.Generator | int = 0) -> None:
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._tables: dict[LatencySpec, NDArray[np.float64]] = {}
        self._grid = np.linspace(0.0, 1.0, _QUANTILES)

    def sample(self, spec: LatencySpec, size: int | None = None) -> float | NDArray[np.float64]:
        """One draw (or ``size`` draws) from ``spec``'s distribution."""
        table = self._tables.get(spec)
        if table is None:
            table = self._tables[spec] = _inverse_cdf(spec)
        u = self._rng.random(size)
        values = np.interp(u, self._grid, table)
        return float(values) if size is None else values

    def read_variable_s(self) -> float:
        """S4ProgramVariableRead (table 5.2)."""
        return float(self.sample(WEBWARE_READ_VARIABLE))

    def write_variable_s(self) -> float:
        """S4ProgramVariableWrite (table 5.3): how long a motion command takes to arrive."""
        return float(self.sample(WEBWARE_WRITE_VARIABLE))

    def read_position_s(self) -> float:
        """S4CurrentPositionGet (table 5.4): how old a reported pose is when it arrives."""
        return float(self.sample(WEBWARE_READ_POSITION))
