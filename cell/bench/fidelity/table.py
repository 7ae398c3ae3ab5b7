"""The simulation's fidelity table: each simulated experiment's figure beside the source's.

Rows come from producers, one per simulated device, registered in `PRODUCERS`;
``cell bench fidelity`` runs them all and prints the table that
docs/simulation-fidelity.md records. A producer takes a seed and returns rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cell.bench.fidelity import ballbar as bx
from cell.bench.fidelity import clamping as cx
from cell.bench.fidelity import drill as dx
from cell.bench.fidelity import module as mx
from cell.bench.fidelity import robot as rx
from cell.bench.fidelity import tracker as tx
from cell.compensation import LoopStatus
from devices.sim.tracker import ION, LTD800, SpeedClass

__all__ = [
    "PRODUCERS",
    "FidelityRow",
    "absolute_error_rows",
    "accuracy_rows",
    "averaging_rows",
    "backlash_rows",
    "clamp_rows",
    "clamping_rows",
    "drill_rows",
    "drilling_rows",
    "markdown_table",
    "module_rows",
    "positioning_rows",
    "resolution_rows",
    "robot_rows",
    "stability_rows",
    "straight_line_rows",
    "tracker_rows",
]

ROBOT_TESTS = "tests/sim/test_robot_fidelity.py"
TRACKER_TESTS = "tests/sim/test_tracker_fidelity.py"
DRILL_TESTS = "tests/sim/test_drill_fidelity.py"
MODULE_TESTS = "tests/sim/test_module_fidelity.py"
CLAMP_TESTS = "tests/sim/test_clamp_fidelity.py"
BALLBAR_TESTS = "tests/sim/test_ballbar_fidelity.py"
MODULE_RUNS = 5


@dataclass(frozen=True)
class FidelityRow:
    """One figure: what the source measured, the accepted band, and what the simulation gives."""

    experiment: str
    source: str
    seed_value: float
    low: float
    high: float
    measured: float
    unit: str
    test: str
    tolerance: str = "±30 %"

    @property
    def passed(self) -> bool:
        return self.low <= self.measured <= self.high

    def seed_text(self) -> str:
        return f"{_fmt(self.seed_value)} {self.unit} ({self.source})"

    def measured_text(self) -> str:
        return f"{_fmt(self.measured)} {self.unit}"

    def __str__(self) -> str:
        verdict = "ok" if self.passed else "OUT OF TOLERANCE"
        return (
            f"{self.experiment}: simulated {self.measured_text()}, source {self.seed_text()}, "
            f"tolerance {self.tolerance} [{_fmt(self.low)}, {_fmt(self.high)}] {self.unit}: "
            f"{verdict}"
        )


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def _within(
    experiment: str,
    source: str,
    seed_value: float,
    measured: float,
    unit: str,
    test: str,
    relative: float = 0.3,
) -> FidelityRow:
    return FidelityRow(
        experiment,
        source,
        seed_value,
        seed_value * (1 - relative),
        seed_value * (1 + relative),
        measured,
        unit,
        test,
        f"±{relative:.0%}".replace("%", " %"),
    )


def straight_line_rows(result: rx.StraightLineResult) -> list[FidelityRow]:
    test = f"{ROBOT_TESTS}::test_straight_line"
    return [
        _within(
            "Robot, MoveL 2 m at 100 mm/s: z variation (detrended, peak to peak)",
            "thesis 5.1.1, fig. 5.3",
            0.6,
            result.z_variation_m * 1e3,
            "mm",
            test,
        ),
        _within(
            "Robot, MoveL 2 m at 100 mm/s: x step where axis 2 reverses (y ≈ 0)",
            "thesis 5.1.1, fig. 5.3",
            0.1,
            result.x_step_m * 1e3,
            "mm",
            test,
        ),
    ]


def backlash_rows(result: rx.BacklashResult) -> list[FidelityRow]:
    return [
        _within(
            "Robot, axis-1 backlash program: mean upper minus mean lower points",
            "thesis 5.1.1, figs. 5.4-5.5",
            0.0075,
            math.degrees(result.backlash_rad),
            "°",
            f"{ROBOT_TESTS}::test_axis1_backlash",
        )
    ]


def resolution_rows(result: rx.ResolutionResult) -> list[FidelityRow]:
    return [
        _within(
            "Robot, 1 µm same-direction steps: size of the realised steps (median)",
            "thesis 5.1.1",
            5.0,
            result.step_m * 1e6,
            "µm",
            f"{ROBOT_TESTS}::test_relative_resolution",
        )
    ]


def absolute_error_rows(result: rx.AbsoluteErrorResult) -> list[FidelityRow]:
    test = f"{ROBOT_TESTS}::test_absolute_error"
    n = len(result.targets)
    calibrated = rx.error_stats(result.calibrated_errors_m)
    raw = rx.error_stats(result.raw_errors_m)
    return [
        _within(
            f"Robot, uncompensated absolute error over {n} poses, after base calibration: max",
            "thesis 1.1.1: ±1 mm",
            1.0,
            calibrated["max_m"] * 1e3,
            "mm",
            test,
        ),
        FidelityRow(
            f"Robot, uncompensated absolute error over {n} poses, in its own base frame: max",
            "thesis 1.1.1: ±1 mm",
            1.0,
            0.5,
            2.0,
            raw["max_m"] * 1e3,
            "mm",
            test,
            "order of magnitude (×½ to ×2)",
        ),
        *(
            FidelityRow(
                f"Robot, uncompensated absolute error over {n} poses, after base calibration: "
                f"{label}",
                "thesis 1.1.1: ±1 mm",
                1.0,
                0.0,
                1.0,
                calibrated[key] * 1e3,
                "mm",
                test,
                "≤ 1 mm",
            )
            for label, key in (("RMS", "rms_m"), ("95th percentile", "p95_m"))
        ),
    ]


def robot_rows(seed: int = 0) -> list[FidelityRow]:
    """Run the four robot experiments for ``seed`` and return their rows."""
    return [
        *straight_line_rows(rx.straight_line(seed)),
        *backlash_rows(rx.axis1_backlash(seed)),
        *resolution_rows(rx.relative_resolution(seed)),
        *absolute_error_rows(rx.absolute_error(seed)),
    ]


def stability_rows(result: tx.StabilityResult) -> list[FidelityRow]:
    """Figs. 5.9-5.10: the 8 s spread at 4 m and where its variance lies."""
    n = len(result.position_peak_m)
    test = f"{TRACKER_TESTS}::test_stability_at_4m"
    return [
        FidelityRow(
            f"Tracker at 4 m, 8 s at 100 Hz: peak position deviation from the mean "
            f"(median of {n} sessions)",
            "thesis 5.2, fig. 5.9: ±0.02-0.03 mm",
            0.025,
            0.020,
            0.030,
            float(np.median(result.position_peak_m)) * 1e3,
            "mm",
            test,
            "the seed's spread",
        ),
        _within(
            f"Tracker at 4 m, 8 s at 100 Hz: peak angle deviation from the mean "
            f"(median of {n} sessions)",
            "thesis 5.2, fig. 5.9: ±0.02°",
            0.02,
            math.degrees(float(np.median(result.angle_peak_rad))),
            "°",
            test,
        ),
        FidelityRow(
            "Tracker at 4 m: share of the position variance below 1 Hz (FFT of 8 s, mean of "
            "sessions)",
            "thesis 5.2, fig. 5.10: most of it",
            50.0,
            50.0,
            100.0,
            float(result.fraction_below_1hz.mean()) * 100.0,
            "%",
            test,
            "> 50 %",
        ),
        FidelityRow(
            "Tracker at 4 m: frequency of the FFT's highest peak (worst session)",
            "thesis 5.2, fig. 5.10: peaks below 1 Hz",
            1.0,
            0.0,
            1.0,
            float(result.peak_frequency_hz.max()),
            "Hz",
            test,
            "< 1 Hz",
        ),
    ]


def averaging_rows(result: tx.AveragingResult) -> list[FidelityRow]:
    """Averaging N samples does not help as σ/√N: the model against a white baseline."""
    test = f"{TRACKER_TESTS}::test_averaging"
    rows = []
    for window, coloured, white in zip(result.windows, result.coloured, result.white, strict=True):
        rows.append(
            FidelityRow(
                f"Tracker at 4 m: σ of {window}-sample means over σ/√{window}, white-noise "
                "tracker of the same σ in the same run",
                "σ/√N holds for white noise",
                1.0,
                0.8,
                1.25,
                white,
                "",
                test,
                "0.8-1.25",
            )
        )
        rows.append(
            FidelityRow(
                f"Tracker at 4 m: σ of {window}-sample means over σ/√{window}, the model",
                "thesis 5.2, fig. 5.10: the variance is below 1 Hz",
                2.0 if window >= 100 else 1.0,
                2.0 if window >= 100 else white,
                math.inf,
                coloured,
                "",
                test,
                "> 2" if window >= 100 else "> the white baseline",
            )
        )
    return rows


_SPEC_PPM = {SpeedClass.STATIC: 10.0, SpeedClass.SLOW: 20.0, SpeedClass.FAST: 40.0}
"""Table 5.5: 2σ of a coordinate, µm per m of range, by target speed."""


def accuracy_rows(results: list[tx.AccuracyResult]) -> list[FidelityRow]:
    """Table 5.5: 2σ of a coordinate, static, slow and fast, within the ppm specification."""
    test = f"{TRACKER_TESTS}::test_absolute_accuracy"
    rows = []
    for r in results:
        ppm = _SPEC_PPM[LTD800.speed_class(r.speed_mps)]
        spec_um = ppm * r.distance_m
        speed = "static" if r.speed_mps == 0.0 else f"{r.speed_mps * 1e3:g} mm/s"
        lateral_um = float(r.position_2sigma_m[1:].max()) * 1e6
        radial_um = float(r.position_2sigma_m[0]) * 1e6
        for label, value, low, tolerance in (
            ("lateral", lateral_um, 0.8 * spec_um, "0.8-1.05 × spec"),
            ("radial", radial_um, 0.0, "≤ 1.05 × spec"),
        ):
            rows.append(
                FidelityRow(
                    f"Tracker at {r.distance_m:g} m, {speed}: 2σ of a {label} coordinate over "
                    "1000 sessions",
                    f"table 5.5: ±{ppm:g} ppm",
                    spec_um,
                    low,
                    1.05 * spec_um,
                    value,
                    "µm",
                    test,
                    tolerance,
                )
            )
        if r.speed_mps == 0.0 and r.distance_m == 4.0:
            rows.append(
                FidelityRow(
                    "Tracker at 4 m, static: 2σ of an orientation angle (worst axis) over 1000 "
                    "sessions",
                    "table 5.5: ±0.02°",
                    0.02,
                    0.016,
                    0.021,
                    math.degrees(float(r.rotation_2sigma_rad.max())),
                    "°",
                    test,
                    "0.8-1.05 × spec",
                )
            )
    return rows


def ion_rows(result: tx.AccuracyResult) -> list[FidelityRow]:
    mpe_um = 10.0 + 0.5 * result.distance_m
    return [
        FidelityRow(
            f"FARO ION at {result.distance_m:g} m, static: 2σ of the distance over 1000 "
            "sessions (MPE taken as 2σ)",
            "Bath sec. 2: MPE 10 µm + 0.5 µm/m",
            mpe_um,
            0.8 * mpe_um,
            1.1 * mpe_um,
            float(result.position_2sigma_m[0]) * 1e6,
            "µm",
            f"{TRACKER_TESTS}::test_absolute_accuracy",
            "0.8-1.1 × MPE",
        )
    ]


def tracker_rows(seed: int = 0) -> list[FidelityRow]:
    """Run the tracker experiments for ``seed`` and return their rows."""
    cases = [(4.0, 0.0), (8.0, 0.0), (4.0, 0.005), (8.0, 0.005), (4.0, 0.05), (8.0, 0.05)]
    return [
        *stability_rows(tx.stability_at_4m(seed)),
        *averaging_rows(tx.averaging(seed)),
        *accuracy_rows([tx.two_sigma(LTD800, d, v, seed) for d, v in cases]),
        *ion_rows(tx.two_sigma(ION, 4.0, 0.0, seed)),
    ]


def drilling_rows(free: dx.DrillingResult, pressed: dx.DrillingResult) -> list[FidelityRow]:
    """Figs. 8.4 and 8.5: the drill's deviation during the feed, without and with pre-pressure."""
    n = len(free.position_peak_m)
    test = f"{DRILL_TESTS}::test_drilling"
    return [
        FidelityRow(
            f"Drilling without pre-pressure: peak position deviation during the feed (median of "
            f"{n} holes)",
            "thesis 8.3, fig. 8.4: 0.1-0.25 mm",
            0.175,
            0.10,
            0.25,
            float(np.median(free.position_peak_m)) * 1e3,
            "mm",
            test,
            "the seed's spread",
        ),
        _within(
            f"Drilling without pre-pressure: peak rotation deviation during the feed (median of "
            f"{n} holes)",
            "thesis 8.3, fig. 8.4: ≈ 0.06°",
            0.06,
            math.degrees(float(np.median(free.rotation_peak_rad))),
            "°",
            test,
        ),
        FidelityRow(
            f"Drilling with pre-pressure: peak position deviation during the feed (median of "
            f"{n} holes)",
            "thesis 8.3, fig. 8.5: ±0.1-0.15 mm band",
            0.125,
            0.10,
            0.15,
            float(np.median(pressed.position_peak_m)) * 1e3,
            "mm",
            test,
            "the seed's spread",
        ),
        FidelityRow(
            f"Drilling with pre-pressure: peak rotation deviation during the feed (median of "
            f"{n} holes)",
            "thesis 8.3, fig. 8.5: within ±0.02°",
            0.02,
            0.0,
            0.026,
            math.degrees(float(np.median(pressed.rotation_peak_rad))),
            "°",
            test,
            "≤ 0.02° + 30 %",
        ),
        FidelityRow(
            "Drilling: mean drift during the feed with pre-pressure, over the drift without",
            "thesis 8.3: smaller deviation with pre-pressure",
            0.33,
            0.0,
            0.33,
            float(np.median(pressed.drift_m) / np.median(free.drift_m)),
            "",
            test,
            "< 1/3",
        ),
    ]


def drill_rows(seed: int = 0) -> list[FidelityRow]:
    """Run the drilling tests for ``seed`` and return their rows."""
    return drilling_rows(dx.drilling(seed, False), dx.drilling(seed, True))


def positioning_rows(results: list[mx.PositioningResult]) -> list[FidelityRow]:
    """Thesis 8.2: a hexapod to ±50 µm / ±0.0005 rad within 10 s, against its friction."""
    n = len(results)
    converged = [r for r in results if r.status is LoopStatus.CONVERGED]
    return [
        FidelityRow(
            f"Hexapod moved 3.7 mm and 5 mrad by the compensation: runs that reach ±50 µm / "
            f"±0.0005 rad (tracker-measured), of {n}",
            "thesis 8.2: it does",
            100.0,
            100.0,
            100.0,
            100.0 * len(converged) / n,
            "%",
            f"{MODULE_TESTS}::test_hexapod_positioning",
            "all",
        ),
        FidelityRow(
            f"Hexapod moved 3.7 mm and 5 mrad: time from the first measurement to tolerance, "
            f"worst of {n} runs",
            "thesis 8.2, fig. 8.1: within 10 s",
            10.0,
            0.0,
            10.0,
            max((r.adjust_s for r in converged), default=math.inf),
            "s",
            f"{MODULE_TESTS}::test_hexapod_positioning",
            "≤ 10 s",
        ),
    ]


def module_rows(seed: int = 0) -> list[FidelityRow]:
    """Run the hexapod reconfiguration `MODULE_RUNS` times for ``seed``; return its rows."""
    runs = range(seed * MODULE_RUNS, (seed + 1) * MODULE_RUNS)
    return positioning_rows([mx.hexapod_positioning(run) for run in runs])


def clamp_rows(results: list[cx.ClampResult]) -> list[FidelityRow]:
    """Clamping a locked module off its Capto: where the contact settles, and that it stays."""
    test = f"{CLAMP_TESTS}::test_clamping"
    rows = []
    for r in results:
        how = "under soft servo" if r.soft else "stiff robot"
        m = r.misalignment
        what = (
            f"Clamping a locked hexapod {np.linalg.norm(m[:3]) * 1e3:.2f} mm / "
            f"{np.linalg.norm(m[3:]) * 1e3:.1f} mrad off its Capto, {how}: the module's push"
        )
        source = "series springs of the robot's measured compliance and the module's"
        rows += [
            _within(
                f"{what}, position",
                source,
                float(np.linalg.norm(r.equilibrium[:3])) * 1e6,
                r.push_position_m * 1e6,
                "µm",
                test,
                relative=0.05,
            ),
            _within(
                f"{what}, rotation",
                source,
                float(np.linalg.norm(r.equilibrium[3:])) * 1e6,
                r.push_rotation_rad * 1e6,
                "µrad",
                test,
                relative=0.05,
            ),
            FidelityRow(
                f"Clamping a locked hexapod, {how}: contact force ripple (peak to peak) over "
                f"{cx.RIPPLE_S:g} s, {cx.CLAMPED_S - cx.RIPPLE_S:g} s after clamping",
                "a stable contact: none",
                0.0,
                0.0,
                0.01,
                r.ripple_N,
                "N",
                test,
                "≤ 0.01 N",
            ),
        ]
    return rows


def clamping_rows(seed: int = 0) -> list[FidelityRow]:
    """Clamp the default cell's hexapod, stiff and under soft servo, for ``seed``."""
    return clamp_rows([cx.clamp_locked_module(seed, soft) for soft in (False, True)])


def ballbar_fidelity_rows(result: bx.BallbarFidelity) -> list[FidelityRow]:
    """Bath table 2, figs. 18 and 31: the 600 mm ballbar without feedback."""
    test = f"{BALLBAR_TESTS}::test_ballbar_without_feedback"
    slow, fast = min(result.spike_m), max(result.spike_m)
    return [
        _within(
            "Bath cell, 600 mm ballbar at 1000 mm/min, no feedback: RMS of the deviation",
            "Bath 6.3, fig. 18: about 140 µm",
            140.0,
            result.rms_m * 1e6,
            "µm",
            test,
        ),
        _within(
            "Bath cell, 600 mm ballbar at 1000 mm/min, no feedback: 95th percentile",
            "Bath 6.3: 240 µm",
            240.0,
            result.p95_m * 1e6,
            "µm",
            test,
        ),
        _within(
            "Bath cell, 600 mm ballbar at 1000 mm/min, no feedback: best-fit radius error",
            "Bath table 2: 0.116-0.138 mm, mean 0.127",
            127.0,
            result.radius_error_m * 1e6,
            "µm",
            test,
        ),
        FidelityRow(
            f"Bath cell, no feedback, {fast:g} mm/min: the spike at the reversals of axes 2, 3 "
            "and 5 (against the arc's trend)",
            "Bath 9: several hundred µm",
            300.0,
            200.0,
            800.0,
            result.spike_m[fast] * 1e6,
            "µm",
            test,
            "200-800 µm",
        ),
        FidelityRow(
            f"Bath cell, no feedback: that spike at {fast:g} over {slow:g} mm/min",
            "Bath fig. 31: it grows with the feed",
            1.0,
            1.0,
            math.inf,
            result.spike_m[fast] / max(result.spike_m[slow], 1e-9),
            "",
            test,
            "> 1",
        ),
    ]


def ballbar_rows(seed: int = 0) -> list[FidelityRow]:
    """Run the Bath ballbar experiments without feedback for ``seed``."""
    return ballbar_fidelity_rows(bx.ballbar_no_feedback(seed))


PRODUCERS: dict[str, Callable[[int], list[FidelityRow]]] = {
    "robot": robot_rows,
    "tracker": tracker_rows,
    "drill": drill_rows,
    "module": module_rows,
    "clamping": clamping_rows,
    "ballbar": ballbar_rows,
}
"""Row producers by simulated device; add one entry per device."""


def markdown_table(rows: list[FidelityRow]) -> str:
    """The rows as the table of docs/simulation-fidelity.md."""
    lines = [
        "| experiment | seed's figure | tolerance | measured | test |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        verdict = "" if row.passed else " **(out of tolerance)**"
        lines.append(
            f"| {row.experiment} | {row.seed_text()} | {row.tolerance} | "
            f"{row.measured_text()}{verdict} | `{row.test}` |"
        )
    return "\n".join(lines)
