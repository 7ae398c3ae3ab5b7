"""Cost of `cell.se3`'s hot-path conversions against scipy's `Rotation`, per call.

Each row times the same inputs through `cell.se3` and through the scipy call a caller would
otherwise make, in the same process run, and gives the medians in µs and their ratio. The
inputs are random rotations (seeded), so every branch of the conversions is met.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from cell import se3


def _median_us(call: Callable[[int], object], calls: int) -> float:
    samples = np.empty(calls)
    for k in range(calls):
        start = time.perf_counter_ns()
        call(k)
        samples[k] = time.perf_counter_ns() - start
    return float(np.median(samples)) / 1e3


def _inputs(calls: int) -> dict[str, list[np.ndarray]]:
    rng = np.random.default_rng(0)
    rotations = Rotation.random(calls, random_state=rng)
    transforms = []
    for rotation, position in zip(rotations, rng.uniform(-4.0, 4.0, (calls, 3)), strict=True):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rotation.as_matrix(), position
        transforms.append(T)
    return {
        "rotvec": list(rotations.as_rotvec() * 1e-3),  # the size of a compensation step
        "matrix": list(rotations.as_matrix()),
        "quat": list(rotations.as_quat(scalar_first=True)),
        "transform": transforms,
    }


def _scipy_inverse(T: np.ndarray) -> np.ndarray:
    rotation = Rotation.from_matrix(T[:3, :3])
    out = np.eye(4)
    out[:3, :3] = rotation.inv().as_matrix()
    out[:3, 3] = -rotation.inv().apply(T[:3, 3])
    return out


def rows(calls: int) -> list[tuple[str, float, float]]:
    """(conversion, cell.se3 µs, scipy µs) medians over ``calls`` calls each."""
    x = _inputs(calls)
    pairs: list[tuple[str, Callable[[int], object], Callable[[int], object]]] = [
        (
            "rotation vector → matrix",
            lambda k: se3.matrix_from_rotvec(x["rotvec"][k]),
            lambda k: Rotation.from_rotvec(x["rotvec"][k]).as_matrix(),
        ),
        (
            "matrix → rotation vector",
            lambda k: se3.rotvec_from_matrix(x["matrix"][k]),
            lambda k: Rotation.from_matrix(x["matrix"][k]).as_rotvec(),
        ),
        (
            "matrix → quaternion (wxyz)",
            lambda k: se3.quat_wxyz_from_matrix(x["matrix"][k]),
            lambda k: Rotation.from_matrix(x["matrix"][k]).as_quat(scalar_first=True),
        ),
        (
            "quaternion (wxyz) → matrix",
            lambda k: se3.matrix_from_quat_wxyz(x["quat"][k]),
            lambda k: Rotation.from_quat(x["quat"][k], scalar_first=True).as_matrix(),
        ),
        (
            "inverse of a rigid transform",
            lambda k: se3.invert_transform(x["transform"][k]),
            lambda k: _scipy_inverse(x["transform"][k]),
        ),
    ]
    return [
        (name, _median_us(ours, calls), _median_us(theirs, calls)) for name, ours, theirs in pairs
    ]


def main(calls: int = 5000) -> None:
    """Print the cost table."""
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"cell.se3 against scipy Rotation: median cost per call, µs ({calls} calls)"
    )
    for column in ("conversion", "cell.se3", "scipy", "scipy / cell.se3"):
        table.add_column(column, justify="left" if column == "conversion" else "right")
    for name, ours, theirs in rows(calls):
        table.add_row(name, f"{ours:.2f}", f"{theirs:.2f}", f"{theirs / ours:.1f} ×")
    Console(width=120).print(table)
