"""A trained compensation model as a file: what it learnt, from what, and how well.

`CompensationModel` wraps a learnt error model (`RidgeErrorModel`, the baseline) or policy
(`DDPGPolicy`, seed 004's method) with the region it was trained for (`Region`), its
training set's description and its validation error. ``correction`` is the one question
the controller asks: by how much to shift the command for a point at this position with
this declared payload. Outside the region it raises `OutOfTrainingRange`, naming the
model file. Stored as JSON (schema ``cell.learning/1``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.learning.ddpg import DDPGPolicy
from cell.learning.ridge import RidgeErrorModel
from cell.learning.samples import OutOfTrainingRange, Region

__all__ = ["SCHEMA", "CompensationModel", "ModelFileError", "OutOfTrainingRange"]

SCHEMA = "cell.learning/1"

Kind = Literal["ridge", "ddpg"]


class ModelFileError(ValueError):
    """A model file that cannot be read; the message names the file and what is wrong."""


@dataclass(frozen=True)
class CompensationModel:
    """A learnt correction with its region, training description and validation error."""

    kind: Kind
    learnt: RidgeErrorModel | DDPGPolicy
    region: Region
    training: dict[str, Any]
    """Where its samples came from: runs, robot, frame, counts, seconds to train."""
    validation: dict[str, float]
    """Mean, p95, max of ‖L − R − prediction‖ (m) on held-out samples, or on a pass."""
    name: str = "model"
    extra: dict[str, Any] = field(default_factory=dict)

    def correction(self, positions_m: ArrayLike, payloads_kg: ArrayLike) -> NDArray[np.float64]:
        """Δ (n, 3) m to add to the command of each ideal position; refuses outside the region.

        Ridge predicts the error e(x) = L − R; the command c must satisfy c + e(c) = x, so
        c = x − e(c), solved by fixed-point iteration (e varies by micrometres over the
        millimetres of the correction: three rounds converge). DDPG's actor is the action.
        """
        p = np.asarray(positions_m, dtype=float).reshape(-1, 3)
        m = np.broadcast_to(np.asarray(payloads_kg, dtype=float), (len(p),))
        self.region.check(p, m, model=self.name)
        if isinstance(self.learnt, DDPGPolicy):
            return self.learnt.action(p, m)
        command = p.copy()
        for _ in range(3):
            command = p - self.learnt.predict(command, m)
        return command - p

    # -- files ------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "kind": self.kind,
            "name": self.name,
            "training": self.training,
            "validation": self.validation,
            "region": self.region.to_json(),
            "learnt": self.learnt.to_json(),
            "extra": self.extra,
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1))
        return path

    @classmethod
    def load(cls, path: str | Path) -> CompensationModel:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelFileError(f"{path}: not a readable model file ({exc})") from exc
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            found = data.get("schema") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(
                f"{path}: schema {found!r} is not {SCHEMA!r}; train the model again with "
                "`cell bench payload --save`"
            )
        try:
            kind = data["kind"]
            learnt: RidgeErrorModel | DDPGPolicy
            if kind == "ridge":
                learnt = RidgeErrorModel.from_json(data["learnt"])
            elif kind == "ddpg":
                learnt = DDPGPolicy.from_json(data["learnt"])
            else:
                raise ModelFileError(f"{path}: kind {kind!r} is neither 'ridge' nor 'ddpg'")
            return cls(
                kind,
                learnt,
                Region.from_json(data["region"]),
                dict(data["training"]),
                {k: float(v) for k, v in data["validation"].items()},
                name=str(data.get("name", path.name)),
                extra=dict(data.get("extra", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, ModelFileError):
                raise
            raise ModelFileError(f"{path}: key or value missing or wrong: {exc!r}") from exc
