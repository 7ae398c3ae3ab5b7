"""A trained model as feed-forward: the correction to add to a command, and where it refuses.

The controller asks it before the tracker loop (`cell.controller.motion.CompensatedMotion`:
the approach lands nearer, so the loop needs fewer corrections) and instead of the loop
where the tracker cannot see. A real-time path loop (250 Hz, 4 ms a cycle) cannot afford
a model evaluation per cycle on a loaded machine: `for_path` evaluates the model once for
a planned path and the loop takes each point's correction by index (``PathFeedforward``).
Positions are those of the controlled point P in the frame the model was trained in (the
journal's: world); payloads are what the controller declares.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.learning.model import CompensationModel
from cell.learning.samples import OutOfTrainingRange

__all__ = ["Feedforward", "PathFeedforward"]


@dataclass(frozen=True)
class PathFeedforward:
    """Corrections (n, 3) m for a planned path's points, for a loop to index each cycle."""

    points_m: NDArray[np.float64]
    corrections_m: NDArray[np.float64]
    payload_kg: float

    def at(self, index: int) -> NDArray[np.float64]:
        return self.corrections_m[min(max(index, 0), len(self.corrections_m) - 1)]


class Feedforward:
    """A `CompensationModel` the controller may consult; refusals are reported, not raised."""

    def __init__(self, model: CompensationModel, source: str = "") -> None:
        self.model = model
        self.source = source or model.name
        self.refusals: list[str] = []

    @classmethod
    def load(cls, path: str | Path) -> Feedforward:
        return cls(CompensationModel.load(path), str(path))

    def correction(self, position_m: ArrayLike, payload_kg: float) -> NDArray[np.float64] | None:
        """Δ (3,) m to add to P's command at this position, or None where the model refuses
        (the reason is kept in ``refusals``: the caller compensates through the tracker)."""
        try:
            return self.model.correction(np.asarray(position_m, dtype=float), payload_kg)[0]
        except OutOfTrainingRange as exc:
            self.refusals.append(f"{self.source}: {exc}")
            return None

    def for_path(self, points_m: ArrayLike, payload_kg: float) -> PathFeedforward:
        """Every point's correction at once; raises `OutOfTrainingRange` if any is refused."""
        points = np.asarray(points_m, dtype=float).reshape(-1, 3)
        return PathFeedforward(points, self.model.correction(points, payload_kg), payload_kg)
