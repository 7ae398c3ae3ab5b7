"""Training samples of the robot's error under load, and the region they cover.

A sample is what one measurement taught: where the robot's model put the controlled point
(R, m), the payload the controller declared (η, kg), and the error the tracker saw there,
L − R (m). A model learnt from samples answers only inside their `Region`: within
``reach_m`` of a trained position and within the trained payloads (plus ``payload_margin_kg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = ["OutOfTrainingRange", "Region", "Samples"]


class OutOfTrainingRange(ValueError):  # noqa: N818 - reads as what happened
    """A payload or position the model was not trained for; the message says which."""


@dataclass(frozen=True)
class Samples:
    """n samples: positions (n, 3) m, payloads (n,) kg, errors L − R (n, 3) m."""

    positions_m: NDArray[np.float64]
    payloads_kg: NDArray[np.float64]
    errors_m: NDArray[np.float64]
    source: str = ""

    def __post_init__(self) -> None:
        p = np.asarray(self.positions_m, dtype=float).reshape(-1, 3)
        m = np.asarray(self.payloads_kg, dtype=float).reshape(-1)
        e = np.asarray(self.errors_m, dtype=float).reshape(-1, 3)
        if not (len(p) == len(m) == len(e)):
            raise ValueError(
                f"samples need as many positions, payloads and errors: {len(p)}, {len(m)}, {len(e)}"
            )
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(m)) and np.all(np.isfinite(e))):
            raise ValueError(f"samples from {self.source or 'the caller'} hold a non-finite value")
        object.__setattr__(self, "positions_m", p)
        object.__setattr__(self, "payloads_kg", m)
        object.__setattr__(self, "errors_m", e)

    def __len__(self) -> int:
        return len(self.payloads_kg)

    def __add__(self, other: Samples) -> Samples:
        return Samples(
            np.concatenate([self.positions_m, other.positions_m]),
            np.concatenate([self.payloads_kg, other.payloads_kg]),
            np.concatenate([self.errors_m, other.errors_m]),
            " + ".join(s for s in (self.source, other.source) if s),
        )

    def split(
        self, validation_fraction: float, rng: np.random.Generator
    ) -> tuple[Samples, Samples]:
        """A random (training, validation) split; the validation part gets the fraction."""
        if not 0.0 < validation_fraction < 1.0 or len(self) < 4:
            raise ValueError(
                f"need 0 < validation fraction < 1 and at least 4 samples, got "
                f"{validation_fraction}, {len(self)}"
            )
        order = rng.permutation(len(self))
        cut = max(1, round(validation_fraction * len(self)))
        return self.subset(order[cut:]), self.subset(order[:cut])

    def subset(self, index: NDArray[np.int64]) -> Samples:
        return Samples(
            self.positions_m[index], self.payloads_kg[index], self.errors_m[index], self.source
        )


@dataclass(frozen=True)
class Region:
    """Where a model was trained: the positions it saw (within ``reach_m``) and the payloads."""

    positions_m: NDArray[np.float64]
    payload_min_kg: float
    payload_max_kg: float
    reach_m: float = 0.02
    payload_margin_kg: float = 0.1

    @classmethod
    def of(cls, samples: Samples, reach_m: float = 0.02, payload_margin_kg: float = 0.1) -> Region:
        # Positions closer than a millimetre add nothing to the test: keep one of each.
        kept = np.unique(np.round(samples.positions_m, 3), axis=0)
        return cls(
            kept,
            float(samples.payloads_kg.min()),
            float(samples.payloads_kg.max()),
            reach_m,
            payload_margin_kg,
        )

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions_m", np.asarray(self.positions_m, dtype=float))
        object.__setattr__(self, "_tree", cKDTree(self.positions_m))

    def check(self, positions_m: ArrayLike, payloads_kg: ArrayLike, model: str = "model") -> None:
        """Raise `OutOfTrainingRange` for the first position or payload outside the region."""
        p = np.asarray(positions_m, dtype=float).reshape(-1, 3)
        m = np.broadcast_to(np.asarray(payloads_kg, dtype=float), (len(p),))
        low, high = (
            self.payload_min_kg - self.payload_margin_kg,
            (self.payload_max_kg + self.payload_margin_kg),
        )
        bad = np.flatnonzero((m < low) | (m > high) | ~np.isfinite(m))
        if bad.size:
            raise OutOfTrainingRange(
                f"{model} was trained for payloads of {self.payload_min_kg:.3f} to "
                f"{self.payload_max_kg:.3f} kg (± {self.payload_margin_kg:g} kg); "
                f"{m[bad[0]]:.3f} kg is outside: train it with that payload, or compensate "
                "through the tracker alone"
            )
        distance, _ = self._tree.query(p)  # type: ignore[attr-defined]
        far = np.flatnonzero(distance > self.reach_m)
        if far.size:
            where = np.round(p[far[0]] * 1e3, 1).tolist()
            raise OutOfTrainingRange(
                f"{model} was not trained near {where} mm: the nearest trained position is "
                f"{distance[far[0]] * 1e3:.1f} mm away (it answers within "
                f"{self.reach_m * 1e3:g} mm of one); train it along this path, or compensate "
                "through the tracker alone"
            )

    def describe(self) -> dict[str, Any]:
        low, high = self.positions_m.min(axis=0), self.positions_m.max(axis=0)
        return {
            "positions": len(self.positions_m),
            "box_mm": [np.round(low * 1e3, 1).tolist(), np.round(high * 1e3, 1).tolist()],
            "payload_kg": [self.payload_min_kg, self.payload_max_kg],
            "reach_mm": self.reach_m * 1e3,
            "payload_margin_kg": self.payload_margin_kg,
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "positions_m": np.round(self.positions_m, 6).tolist(),
            "payload_min_kg": self.payload_min_kg,
            "payload_max_kg": self.payload_max_kg,
            "reach_m": self.reach_m,
            "payload_margin_kg": self.payload_margin_kg,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Region:
        return cls(
            np.asarray(data["positions_m"], dtype=float).reshape(-1, 3),
            float(data["payload_min_kg"]),
            float(data["payload_max_kg"]),
            float(data["reach_m"]),
            float(data["payload_margin_kg"]),
        )


def error_statistics(residuals_m: NDArray[np.float64]) -> dict[str, float]:
    """Mean, p95 and max of the residual norms (m)."""
    norms = np.linalg.norm(np.asarray(residuals_m).reshape(-1, 3), axis=1)
    if norms.size == 0:
        return {"mean_m": math.nan, "p95_m": math.nan, "max_m": math.nan}
    return {
        "mean_m": float(norms.mean()),
        "p95_m": float(np.percentile(norms, 95)),
        "max_m": float(norms.max()),
    }
