"""The baseline: the error L − R as ridge regression on position and payload.

A joint-stiffness robot's error at a point is its geometric error there plus its payload's
deflection, δx = J·K⁻¹·Jᵀ·W(η) (the virtual joint method, seed 004 refs. [4], [5]), which
is linear in the mass η.
Over a working region of some centimetres both vary smoothly with position, so the error
is fitted as Σ_k φ_k(x)·(a_k + b_k·η): φ the monomials of the normalised position up to
``degree`` (3: 20 terms), times 1 and η, for each coordinate; ridge-regularised least
squares, λ chosen on a held-out part of the samples (Hastie et al., *Elements of
Statistical Learning*, 3.4.1).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.learning.samples import Samples, error_statistics

__all__ = ["RidgeErrorModel", "fit_ridge"]

LAMBDAS = (1e-8, 1e-6, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)


def _exponents(degree: int) -> list[tuple[int, int, int]]:
    powers = range(degree + 1)
    return [(a, b, c) for a, b, c in itertools.product(powers, repeat=3) if a + b + c <= degree]


@dataclass(frozen=True)
class RidgeErrorModel:
    """e(x, η) = Σ φ_k(x̃)·(a_k + b_k·η̃), x̃ and η̃ normalised to the training data."""

    center_m: NDArray[np.float64]
    scale_m: float
    payload_center_kg: float
    payload_scale_kg: float
    degree: int
    coefficients: NDArray[np.float64]  # (features, 3)
    lam: float

    def features(self, positions_m: ArrayLike, payloads_kg: ArrayLike) -> NDArray[np.float64]:
        p = (np.asarray(positions_m, dtype=float).reshape(-1, 3) - self.center_m) / self.scale_m
        eta = np.broadcast_to(np.asarray(payloads_kg, dtype=float), (len(p),))
        eta = (eta - self.payload_center_kg) / self.payload_scale_kg
        phi = np.stack([np.prod(p**e, axis=1) for e in _exponents(self.degree)], axis=1)
        return np.concatenate([phi, phi * eta[:, None]], axis=1)

    def predict(self, positions_m: ArrayLike, payloads_kg: ArrayLike) -> NDArray[np.float64]:
        """The error L − R (n, 3) m expected at these positions and payloads."""
        return self.features(positions_m, payloads_kg) @ self.coefficients

    def to_json(self) -> dict[str, Any]:
        return {
            "center_m": self.center_m.tolist(),
            "scale_m": self.scale_m,
            "payload_center_kg": self.payload_center_kg,
            "payload_scale_kg": self.payload_scale_kg,
            "degree": self.degree,
            "coefficients": self.coefficients.tolist(),
            "lambda": self.lam,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RidgeErrorModel:
        return cls(
            np.asarray(data["center_m"], dtype=float),
            float(data["scale_m"]),
            float(data["payload_center_kg"]),
            float(data["payload_scale_kg"]),
            int(data["degree"]),
            np.asarray(data["coefficients"], dtype=float),
            float(data["lambda"]),
        )


def _solve(X: NDArray[np.float64], Y: NDArray[np.float64], lam: float) -> NDArray[np.float64]:
    n = X.shape[1]
    A = X.T @ X + lam * len(X) * np.eye(n)
    return np.asarray(np.linalg.solve(A, X.T @ Y), dtype=np.float64)


def fit_ridge(
    training: Samples,
    validation: Samples,
    degree: int = 3,
    lambdas: tuple[float, ...] = LAMBDAS,
) -> tuple[RidgeErrorModel, dict[str, float]]:
    """Fit on ``training``, pick λ by the mean error on ``validation``, refit on both.

    Returns the model and its validation statistics (mean, p95, max of ‖residual‖, m) at
    the chosen λ, measured before the refit.
    """
    if len(training) < 2 or len(validation) < 1:
        raise ValueError(
            f"need training and validation samples, got {len(training)}, {len(validation)}"
        )
    both = training + validation
    center = 0.5 * (both.positions_m.min(axis=0) + both.positions_m.max(axis=0))
    scale = float(max(np.abs(both.positions_m - center).max(), 1e-3))
    eta_center = float(0.5 * (both.payloads_kg.min() + both.payloads_kg.max()))
    eta_scale = float(max(0.5 * np.ptp(both.payloads_kg), 0.1))

    def model(coefficients: NDArray[np.float64], lam: float) -> RidgeErrorModel:
        return RidgeErrorModel(center, scale, eta_center, eta_scale, degree, coefficients, lam)

    blank = model(np.zeros((1, 3)), 0.0)
    X_train = blank.features(training.positions_m, training.payloads_kg)
    X_valid = blank.features(validation.positions_m, validation.payloads_kg)
    best: tuple[float, float, dict[str, float]] | None = None
    for lam in lambdas:
        coefficients = _solve(X_train, training.errors_m, lam)
        stats = error_statistics(X_valid @ coefficients - validation.errors_m)
        if best is None or stats["mean_m"] < best[0]:
            best = (stats["mean_m"], lam, stats)
    assert best is not None
    _, lam, stats = best
    X_both = blank.features(both.positions_m, both.payloads_kg)
    return model(_solve(X_both, both.errors_m, lam), lam), stats
