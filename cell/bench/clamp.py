"""Clamping a locked module off its Capto, stiff and under soft servo, over seeded cells.

Each seed's cell (its robot, its hexapod) runs `cell.bench.fidelity.clamping`: the open
chuck aligned 0.5 mm / 1.9 mrad off the locked hexapod's Capto, clamped. The table gives how
far the chuck pushes the module, which eq. 6.19 (thesis 6.4) builds into T_c2_capto, how
close the contact settles to the series-spring equilibrium, its ripple once settled, and the
contact force; p50 / p95 / max over the seeds.
"""

from __future__ import annotations

import time

import numpy as np

from cell.bench.fidelity.clamping import MISALIGNMENT, ClampResult, clamp_locked_module

__all__ = ["main"]


def _stats(values: list[float]) -> tuple[str, str, str]:
    a = np.array(values)
    return tuple(f"{v:.3g}" for v in (np.median(a), np.percentile(a, 95), a.max()))  # type: ignore[return-value]


def main(seeds: int = 10, seed0: int = 0) -> None:
    """Print the table."""
    from rich.console import Console
    from rich.table import Table

    started = time.perf_counter()
    results: dict[bool, list[ClampResult]] = {False: [], True: []}
    for seed in range(seed0, seed0 + seeds):
        for soft in (False, True):
            results[soft].append(clamp_locked_module(seed, soft))
    elapsed = time.perf_counter() - started
    offset = MISALIGNMENT
    table = Table(
        title=(
            f"Clamping the locked hexapod {np.linalg.norm(offset.position) * 1e3:.2f} mm / "
            f"{np.linalg.norm(offset.rotvec) * 1e3:.2f} mrad off its Capto, seeds "
            f"{seed0}-{seed0 + seeds - 1} (simulated time, one process, {elapsed:.0f} s)"
        ),
        caption="push: the module's wind-up while clamped (eq. 6.19 inherits it); "
        "equilibrium: |z − z*| / |z*| against two springs in series of the robot's measured "
        "compliance and the module's; ripple: the contact force, peak to peak, 1.8-2 s after "
        "clamping",
    )
    table.add_column("quantity")
    table.add_column("robot")
    table.add_column("unit")
    for column in ("p50", "p95", "max"):
        table.add_column(column, justify="right")
    quantities = (
        ("push, position", "µm", lambda r: r.push_position_m * 1e6),
        ("push, rotation", "µrad", lambda r: r.push_rotation_rad * 1e6),
        ("equilibrium error", "%", lambda r: r.equilibrium_error * 100),
        ("contact force", "N", lambda r: r.force_N),
        ("ripple", "N", lambda r: r.ripple_N),
    )
    for name, unit, of in quantities:
        for soft in (False, True):
            table.add_row(
                name,
                "soft servo" if soft else "stiff",
                unit,
                *_stats([of(r) for r in results[soft]]),
            )
    Console(width=140).print(table)
