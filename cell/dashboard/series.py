"""Time series: convergence per iteration, per-axis deviation and correction, drilling deviation.

Entity paths, one entity per plot with its series as the scalars' instances
(µm and µrad, so that the plots read like thesis figs. 8.1, 8.4, 8.5)::

    /metrics/convergence/eps_p       log₁₀(ε_p / a_p) of each iteration of the current
                                     compensated task, a bar per iteration (0 is a_p)
    /metrics/convergence/eps_r       log₁₀(ε_r / a_r), the same
    /metrics/eps_p                   [ε_p, a_p] at each iteration's time, µm
    /metrics/eps_r                   [ε_r, a_r] at each iteration's time, µrad
    /metrics/deviation               L − B per iteration, world x, y, z, µm
    /metrics/deviation_rotation      rotation vector of L·B⁻¹, µrad
    /metrics/correction              S − R, the robot's correction, µm
    /metrics/correction_rotation     rotation vector of S·R⁻¹, µrad
    /metrics/drilling                L − B while drilling, µm
    /metrics/drilling_rotation       µrad
    /metrics/path/<task>/pass_<n>    a path's measured error along it, x, y, z and ‖E‖, mm,
                                     on the timeline ``path_mm`` (arc length, 0.1 mm steps):
                                     pass 0 is the program as written, pass 1 after a
                                     correction (seed 002), so before and after overlay
    /metrics/path_error              the real-time loop's error, norm and [x, y, z], µm
    /metrics/path_correction         its cumulative correction, base x, y, z, µm
    /metrics/override                its speed override, %
    /ballbar                         the ballbar's polar plot (simulation truth), 2D

The convergence charts are against the iteration and on a log scale (Rerun's plots have no
log axis, so the bars are the decades themselves): a loop's first step from millimetres and its
last within micrometres read on one chart, and the tolerance is the zero line of both.
Per-axis components are in world (tracker) axes, as the thesis plots them;
a rotation's components are those of its rotation vector, which for the small
angles here are the angles about x, y and z (γ, β, α of the thesis to first order).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from cell.geometry import Pose

CONVERGENCE_P = "/metrics/convergence/eps_p"
CONVERGENCE_R = "/metrics/convergence/eps_r"
EPS_P = "/metrics/eps_p"
EPS_R = "/metrics/eps_r"
DEVIATION = "/metrics/deviation"
DEVIATION_ROTATION = "/metrics/deviation_rotation"
CORRECTION = "/metrics/correction"
CORRECTION_ROTATION = "/metrics/correction_rotation"
DRILLING = "/metrics/drilling"
DRILLING_ROTATION = "/metrics/drilling_rotation"
PATH = "/metrics/path"
PATH_TIMELINE = "path_mm"
PATH_COLOURS = ((230, 60, 60), (60, 190, 90), (70, 120, 255), (230, 160, 40))
"""‖E‖ per correction pass: the raw path red, the first correction green, ..."""
PATH_ERROR = "/metrics/path_error"
PATH_CORRECTION = "/metrics/path_correction"
OVERRIDE = "/metrics/override"
BALLBAR = "/ballbar"
BALLBAR_MAGNIFICATION = 500.0
"""The polar plot's deviations are drawn this much larger than the circle (1 µm → 0.5 mm)."""

DEFAULT_TOLERANCE_POSITION_M = 50e-6
DEFAULT_TOLERANCE_ROTATION_RAD = 0.0005
"""Thesis 4.6: ε_p ≤ 0.05 mm and ε_r ≤ 0.0005 rad, when the event does not say."""

AXES = ("x", "y", "z")
AXIS_COLOURS = ((230, 60, 60), (60, 190, 90), (70, 120, 255))
TOLERANCE_COLOUR = (150, 150, 150)


def difference(reference: Pose, pose: Pose) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``pose − reference`` per world axis: position difference (m) and rotation vector (rad).

    The rotation is that of pose.rot·reference.rotᵀ, expressed in world, so
    `difference(B, L)` is the deviation the tracker sees and its norms are
    ε_p and ε_r (thesis eqs. 4.15-4.16).
    """
    dp = pose.position - reference.position
    return dp, (pose.rotation * reference.rotation.inv()).as_rotvec()


def log_styles(rec: rr.RecordingStream) -> None:
    """Series names and colours, logged once as static data."""
    for path, names in ((EPS_P, ["ε_p", "a_p"]), (EPS_R, ["ε_r", "a_r"])):
        rec.log(
            path,
            rr.SeriesLines(
                names=names, colors=[AXIS_COLOURS[2], TOLERANCE_COLOUR], widths=[2.0, 1.0]
            ),
            static=True,
        )
    for path, prefix in (
        (DEVIATION, "L − B "),
        (DEVIATION_ROTATION, "L − B r"),
        (CORRECTION, "S − R "),
        (CORRECTION_ROTATION, "S − R r"),
        (DRILLING, "deviation "),
        (DRILLING_ROTATION, "deviation r"),
        (PATH_CORRECTION, "correction "),
    ):
        names = [f"{prefix}{axis}" for axis in AXES]
        rec.log(path, rr.SeriesLines(names=names, colors=list(AXIS_COLOURS)), static=True)


@dataclass
class Convergence:
    """The iterations of one compensated task so far: ε and the tolerance of each."""

    task_id: str
    iterations: list[int] = field(default_factory=list)
    eps_p_m: list[float] = field(default_factory=list)
    eps_r_rad: list[float] = field(default_factory=list)
    a_p_m: list[float] = field(default_factory=list)
    a_r_rad: list[float] = field(default_factory=list)

    def add(self, iteration: int, eps_p_m: float, eps_r_rad: float, a_p: float, a_r: float) -> None:
        self.iterations.append(iteration)
        self.eps_p_m.append(eps_p_m)
        self.eps_r_rad.append(eps_r_rad)
        self.a_p_m.append(a_p)
        self.a_r_rad.append(a_r)


def decades(values: list[float], tolerances: list[float]) -> NDArray[np.float64]:
    """log₁₀(value / tolerance): 0 at the tolerance, 1 ten times it; an exact 0 is −3."""
    ratio = np.asarray(values, dtype=float) / np.asarray(tolerances, dtype=float)
    return np.log10(np.maximum(ratio, 1e-3))


def log_convergence(rec: rr.RecordingStream, convergence: Convergence) -> None:
    """The task's iterations as bars against the iteration number, in decades of tolerance."""
    x = np.asarray(convergence.iterations, dtype=float)
    for path, values, tolerances, colour in (
        (CONVERGENCE_P, convergence.eps_p_m, convergence.a_p_m, AXIS_COLOURS[2]),
        (CONVERGENCE_R, convergence.eps_r_rad, convergence.a_r_rad, AXIS_COLOURS[0]),
    ):
        rec.log(path, rr.BarChart(decades(values, tolerances), abscissa=x, color=colour))


def log_iteration(
    rec: rr.RecordingStream,
    B: Pose,
    L: Pose,
    R: Pose,
    S: Pose,
    eps_p_m: float,
    eps_r_rad: float,
    tolerance_position_m: float | None,
    tolerance_rotation_rad: float | None,
) -> None:
    """One compensation iteration: ε_p, ε_r against their tolerances, deviation, correction."""
    a_p = tolerance_position_m or DEFAULT_TOLERANCE_POSITION_M
    a_r = tolerance_rotation_rad or DEFAULT_TOLERANCE_ROTATION_RAD
    rec.log(EPS_P, rr.Scalars([eps_p_m * 1e6, a_p * 1e6]))
    rec.log(EPS_R, rr.Scalars([eps_r_rad * 1e6, a_r * 1e6]))
    dp, dr = difference(B, L)
    rec.log(DEVIATION, rr.Scalars(dp * 1e6))
    rec.log(DEVIATION_ROTATION, rr.Scalars(dr * 1e6))
    cp, cr = difference(R, S)
    rec.log(CORRECTION, rr.Scalars(cp * 1e6))
    rec.log(CORRECTION_ROTATION, rr.Scalars(cr * 1e6))


def log_path_deviation(
    rec: rr.RecordingStream,
    task_id: str,
    correction_pass: int,
    arc_m: list[float],
    error_m: list[tuple[float, float, float]],
) -> None:
    """A path's error along its arc length (seed 002, figs. 10-12, against the path)."""
    entity = f"{PATH}/{task_id}/pass_{correction_pass}"
    colour = PATH_COLOURS[min(correction_pass, len(PATH_COLOURS) - 1)]
    names = [f"pass {correction_pass} {axis}" for axis in AXES] + [f"pass {correction_pass} ‖E‖"]
    rec.log(
        entity,
        rr.SeriesLines(names=names, colors=[*AXIS_COLOURS, colour], widths=[1, 1, 1, 2.5]),
        static=True,
    )
    errors = np.asarray(error_m, dtype=float) * 1e3
    for s, e in zip(arc_m, errors, strict=True):
        rec.set_time(PATH_TIMELINE, sequence=round(s * 1e4))
        rec.log(entity, rr.Scalars([*e, float(np.linalg.norm(e))]))
    rec.disable_timeline(PATH_TIMELINE)


def log_path_styles(rec: rr.RecordingStream) -> None:
    names = ["‖b‖", "x", "y", "z"]
    colours = [TOLERANCE_COLOUR, *AXIS_COLOURS]
    rec.log(PATH_ERROR, rr.SeriesLines(names=names, colors=colours), static=True)
    rec.log(OVERRIDE, rr.SeriesLines(names=["override"], colors=[AXIS_COLOURS[2]]), static=True)


def log_realtime(
    rec: rr.RecordingStream,
    error_m: tuple[float, float, float],
    correction_m: tuple[float, float, float],
    override: float,
) -> None:
    """The real-time loop's state: its error (the path error of Bath eqs. 8-13), its
    cumulative correction and its speed override."""
    e = np.asarray(error_m) * 1e6
    rec.log(PATH_ERROR, rr.Scalars([float(np.linalg.norm(e)), *e.tolist()]))
    rec.log(PATH_CORRECTION, rr.Scalars(np.asarray(correction_m) * 1e6))
    rec.log(OVERRIDE, rr.Scalars([override * 100.0]))


def log_ballbar(
    rec: rr.RecordingStream,
    direction: str,
    radius_m: float,
    angles_rad: list[float],
    deviations_m: list[float],
    rms_m: float,
) -> None:
    """The ballbar's polar plot as Renishaw draws it: the reference circle and each
    direction's reading, deviations magnified `BALLBAR_MAGNIFICATION` times (mm on the plot)."""
    theta = np.linspace(0.0, 2.0 * np.pi, 361)
    r0 = radius_m * 1e3
    rec.log(
        f"{BALLBAR}/reference",
        rr.LineStrips2D(
            [np.column_stack([r0 * np.cos(theta), r0 * np.sin(theta)])], colors=[TOLERANCE_COLOUR]
        ),
        static=True,
    )
    a = np.asarray(angles_rad)
    r = r0 + np.asarray(deviations_m) * 1e3 * BALLBAR_MAGNIFICATION
    colour = AXIS_COLOURS[0] if direction == "ccw" else AXIS_COLOURS[2]
    rec.log(
        f"{BALLBAR}/{direction}",
        rr.LineStrips2D(
            [np.column_stack([r * np.cos(a), r * np.sin(a)])],
            colors=[colour],
            labels=[
                f"{direction}: RMS {rms_m * 1e6:.1f} µm (×{BALLBAR_MAGNIFICATION:g}, sim truth)"
            ],
        ),
    )


def log_drilling(rec: rr.RecordingStream, B: Pose, L: Pose) -> None:
    """The live deviation of the controlled point while the process runs (figs. 8.4-8.5)."""
    dp, dr = difference(B, L)
    rec.log(DRILLING, rr.Scalars(dp * 1e6))
    rec.log(DRILLING_ROTATION, rr.Scalars(dr * 1e6))
