"""What a path task journals, and the arrays the correction takes from it.

A ``polyline`` run writes one `PathRecord` to its run folder
(``runs/<run>/path-<n>-<task>.json``): the program as the controller sent it (points in
world, feed, acceleration, the pause, the machining part), the path it was meant to follow
(the targets, the points themselves for a first run), the frames it was run with
(T_world_base, T_flange_P, T_reflector_P) and every ok sample of the tracker or CMM from
the start of the pause to after the end of the path, as the reflector's pose with the
device's own time stamp. That is all the off-line correction needs: it never reads the
robot's reports, as the seed's C-track data and NC program were all it had (3.3.1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from cell.correction.errors import CorrectionError
from cell.correction.program import Program
from cell.pose_model import PoseModel

__all__ = ["FORMAT", "Measured", "PathRecord", "PathSample"]

FORMAT: Literal["cell-path/1"] = "cell-path/1"


class PathSample(BaseModel):
    """One ok sample: the device's time (s, its own clock) and T_world_reflector."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    t_s: float
    T_world_reflector: PoseModel


class PathRecord(BaseModel):
    """One run of a path task, as journaled (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["cell-path/1"] = FORMAT
    run_id: str
    task_index: int = Field(ge=0)
    task_id: str
    task_file: str
    sourceline: int = Field(0, ge=0)
    point: str
    speed_mps: float = Field(gt=0.0)
    accel_mps2: float | None = Field(None, gt=0.0, description="None: constant feed")
    pause_s: float = Field(ge=0.0)
    cut: tuple[int, int] | None = Field(None, description="0-based first and last point cut")
    correction_pass: int = Field(0, ge=0)
    points: list[PoseModel] = Field(min_length=2, description="the program as run, world")
    targets: list[PoseModel] = Field(min_length=2, description="the path wanted, world")
    T_world_base: PoseModel
    T_flange_P: PoseModel
    T_reflector_P: PoseModel
    tracker: str = Field(description="the measuring device, e.g. tracker/cmm1")
    sigma_position_m: float | None = Field(None, description="the device's stated 1σ")
    sigma_rotation_rad: float | None = None
    samples: list[PathSample]
    rejected: int = Field(0, ge=0, description="samples without a reading (beam, range)")

    def programs(self) -> tuple[Program, Program]:
        """(the program that ran, the path wanted), with the same time law and cut."""
        if len(self.targets) != len(self.points):
            raise CorrectionError(
                f"{self.task_id}: {len(self.points)} points but {len(self.targets)} targets"
            )
        ran = _program(self.points, self)
        wanted = _program(self.targets, self)
        return ran, wanted

    def measured(self) -> Measured:
        """The controlled point P as measured: L = T_world_reflector · T_reflector_P."""
        if len(self.samples) < 10:
            raise CorrectionError(
                f"the record of {self.task_id} holds {len(self.samples)} ok samples; the "
                "tracker did not see the path (line of sight, range)"
            )
        t = np.array([s.t_s for s in self.samples])
        order = np.argsort(t, kind="stable")
        T = np.array([s.T_world_reflector.to_pose().matrix for s in self.samples])[order]
        L = T @ self.T_reflector_P.to_pose().matrix
        return Measured(t[order], L[:, :3, 3].copy(), L[:, :3, :3].copy())


@dataclass(frozen=True)
class Measured:
    """Times (device clock, s), positions (m) and rotations of P as measured."""

    t_s: NDArray[np.float64]
    positions_m: NDArray[np.float64]
    rotations: NDArray[np.float64]


def _program(poses: list[PoseModel], record: PathRecord) -> Program:
    positions = np.array([p.position_m for p in poses])
    rotations = Rotation.from_quat(
        np.array([p.quat_wxyz for p in poses]), scalar_first=True
    ).as_matrix()
    try:
        return Program(positions, record.speed_mps, record.accel_mps2, rotations, record.cut)
    except ValueError as exc:
        raise CorrectionError(f"the program of {record.task_id}: {exc}") from exc
