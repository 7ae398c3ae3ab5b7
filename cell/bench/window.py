"""The averaging window against the tracker's spectrum: what a longer window buys at P.

For window lengths from 0.1 s to 5 s, the model's figures (`cell.uncertainty`) beside the
simulated LTD800's: the vibration's variance left in a window mean, the 2σ spread of
window means at the hexapod's capto (the repeatability part of U(P)) and of the reflector's
orientation, each measured over tracker sessions (seeds, each with its own bias) with the
session's mean removed, and the whole U(P) at the capto (bias included). The window the
controller takes by default is `cell.uncertainty.choose_window`'s.
"""

from __future__ import annotations

import math

import numpy as np

from cell.celldesc import load_cell
from cell.geometry import Pose, mean_pose
from cell.uncertainty import LTD800, choose_window, point_uncertainty, window_variance_ratio
from devices.sim.tracker import LTD800 as SIM_LTD800
from devices.sim.tracker import SimTracker

__all__ = ["WINDOWS_S", "capto_at_hexapod_reference", "main", "measure"]

WINDOWS_S = (0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 5.0)
GAP_S = 3.0  # between two windows of a session: the loop's settle, motion and law


def capto_at_hexapod_reference() -> tuple[Pose, Pose]:
    """T_world_reflector (on c2) and T_reflector_capto with the chuck's capto at the
    hexapod's reference of tasks/hexapod.xml, through the default cell's nominal relations."""
    cell = load_cell()
    mounts = cell.robot.mounts
    assert cell.tracker.reflector_adapter is not None
    assert cell.robot.chuck_capto is not None
    T_flange_reflector = mounts["c2"].to_pose() @ cell.tracker.reflector_adapter.to_pose()
    T_flange_capto = mounts["chuck"].to_pose() @ cell.robot.chuck_capto.to_pose()
    T_reflector_capto = T_flange_reflector.inv() @ T_flange_capto
    T_world_capto = Pose.from_euler_zyx([4.003, 0.3525, -0.288], 3.151593, -0.004, 0.006)
    return T_world_capto @ T_reflector_capto.inv(), T_reflector_capto


def _two_sigma_worst(samples: np.ndarray) -> float:
    return 2.0 * math.sqrt(float(np.linalg.eigvalsh(np.cov(samples.T))[-1]))


def measure(window_s: float, sessions: int, windows: int) -> tuple[float, float]:
    """2σ (worst direction) of window means of the capto's position (m) and of the
    reflector's orientation (rad), each session's mean removed."""
    T_world_reflector, T_reflector_capto = capto_at_hexapod_reference()
    truth = T_world_reflector @ T_reflector_capto
    n = round(window_s * SIM_LTD800.sample_rate_hz)
    period = 1.0 / SIM_LTD800.sample_rate_hz
    positions, angles = [], []
    for seed in range(sessions):
        tracker = SimTracker(SIM_LTD800, seed=1000 + seed)
        t, p, r = 0.0, [], []
        for _ in range(windows):
            poses = []
            for _ in range(n):
                reading = tracker.sample(t, T_world_reflector)
                assert reading.pose is not None
                poses.append(reading.pose)
                t += period
            t += GAP_S
            mean = mean_pose(poses)
            p.append((mean @ T_reflector_capto).position - truth.position)
            r.append(
                Pose.from_matrix_unchecked(mean.matrix @ T_world_reflector.inv().matrix).rotvec
            )
        positions.append(np.array(p) - np.mean(p, axis=0))
        angles.append(np.array(r) - np.mean(r, axis=0))
    return _two_sigma_worst(np.concatenate(positions)), _two_sigma_worst(np.concatenate(angles))


def main(sessions: int = 12, windows: int = 15) -> None:
    """Print the table."""
    from rich.console import Console
    from rich.table import Table

    T_world_reflector, T_reflector_capto = capto_at_hexapod_reference()
    chosen = choose_window(LTD800)
    table = Table(
        title=(
            "Averaging window, LTD800 at the hexapod's reference "
            f"({np.linalg.norm(T_world_reflector.position):.2f} m, capto "
            f"{np.linalg.norm(T_reflector_capto.position) * 1e3:.0f} mm from the reflector); "
            f"{sessions} sessions × {windows} windows, {GAP_S:g} s apart"
        ),
        caption=(
            "vib. left: the vibration's variance a window mean keeps (model); U_rep: 2σ of "
            "window means at the capto, worst direction; angle: 2σ of the reflector's "
            "orientation; U: U(P) with the bias (model, k = 2). "
            f"choose_window: {chosen:g} s (the vibration's variance halved)"
        ),
    )
    for column in (
        "window s",
        "N",
        "vib. left",
        "U_rep µm model",
        "U_rep µm sim",
        "angle µrad model",
        "angle µrad sim",
        "U µm model",
    ):
        table.add_column(column, justify="right")
    for window in WINDOWS_S:
        u = point_uncertainty(LTD800, T_world_reflector, T_reflector_capto, window)
        ratio = window_variance_ratio(
            window, LTD800.vibration_corner_hz, LTD800.vibration_damping, LTD800.sample_rate_hz
        )
        measured_p, measured_r = measure(window, sessions, windows)
        assert u.repeat_rotation_rad is not None
        table.add_row(
            f"{window:g}" + (" ←" if window == chosen else ""),
            str(u.samples),
            f"{ratio:.2f}",
            f"{u.repeat_position_m * 1e6:.1f}",
            f"{measured_p * 1e6:.1f}",
            f"{u.repeat_rotation_rad * 1e6:.0f}",
            f"{measured_r * 1e6:.0f}",
            f"{u.position_m * 1e6:.1f}",
        )
    Console(width=150).print(table)
