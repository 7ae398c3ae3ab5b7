"""The laser tracker's stream and commands."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field, model_validator
from scipy.spatial.transform import Rotation

from cell.geometry import Pose, mean_pose
from cell.pose_model import PoseModel, Vector3
from cell.protocol.messages import Message, Name, StreamMessage, Text
from cell.uncertainty import TrackerModel

__all__ = [
    "SelectTarget",
    "TrackerMeasure",
    "TrackerMeasurement",
    "TrackerMode",
    "TrackerSample",
    "TrackerStatus",
    "TrackerUncertainty",
]

TrackerMode = Literal["6dof", "3dof"]
TrackerStatus = Literal[
    "ok", "beam_broken", "out_of_angle", "out_of_range", "stopped", "acquiring", "no_target"
]
"""Why a sample does or does not carry a reading: ``acquiring`` while the tracker re-locks
after a break (the distance meter re-initialises), ``no_target`` when no reflector is in
the beam's reach, ``stopped`` after the ``stop`` command."""


class TrackerSample(StreamMessage):
    """One tracker reading of the selected target, in the tracker frame (world).

    In 6DOF mode (LTD800 with a 6DOF reflector) ``T_world_reflector`` is set;
    in 3DOF mode (FARO ION, an SMR) only ``position_m``. A sample whose status
    is not ``ok`` carries neither.
    """

    target: Name = Field(description="name of the reflector or SMR being tracked")
    mode: TrackerMode
    status: TrackerStatus
    T_world_reflector: PoseModel | None = None
    position_m: Vector3 | None = Field(None, description="3DOF: the SMR centre in world, m")
    sigma_position_m: float | None = Field(None, ge=0.0, description="1σ position, m")
    sigma_rotation_rad: float | None = Field(None, ge=0.0, description="1σ rotation, rad")
    reason: Text = Field("", description="why a sample that is not ok carries no reading")

    @model_validator(mode="after")
    def _reading_matches_status(self) -> TrackerSample:
        if self.status == "ok":
            if self.mode == "6dof" and self.T_world_reflector is None:
                raise ValueError("an ok 6dof sample needs T_world_reflector")
            if self.mode == "3dof" and self.position_m is None:
                raise ValueError("an ok 3dof sample needs position_m")
        elif self.T_world_reflector is not None or self.position_m is not None:
            raise ValueError(f"a sample with status {self.status!r} carries no reading")
        return self

    @property
    def position(self) -> tuple[float, float, float] | None:
        """The measured position in either mode, m."""
        if self.T_world_reflector is not None:
            return self.T_world_reflector.position_m
        return self.position_m


class TrackerMeasure(Message):
    """Command ``measure``: average N samples or a time window (mean of rotations: thesis 3.2.5).

    The answer must come within the query's deadline; the agent stops
    collecting early enough to reply in time and says how many it got.
    """

    samples: int | None = Field(
        None, gt=0, le=100_000, description="number of ok samples to average"
    )
    window_s: float | None = Field(None, gt=0.0, le=600.0, description="or: averaging window, s")
    min_samples: int = Field(
        1, gt=0, le=100_000, description="fewer ok samples than this is a failure"
    )

    @model_validator(mode="after")
    def _one_of(self) -> TrackerMeasure:
        if (self.samples is None) == (self.window_s is None):
            raise ValueError("give exactly one of samples or window_s")
        return self


class TrackerMeasurement(Message):
    """The answer to ``measure``: the mean of the ok samples with their spread.

    The rotation mean is the chordal L2 mean (`cell.geometry.mean_pose`),
    not an average of quaternion components. ``std_position_m`` is
    sqrt(Σ‖p_i − p̄‖² / (n − 1)), the 3D spread; ``std_rotation_rad`` the same
    over the angles between each sample and the mean rotation.
    """

    target: str
    mode: TrackerMode
    status: TrackerStatus = "ok"
    n: int = Field(ge=0, description="ok samples averaged")
    n_rejected: int = Field(0, ge=0, description="samples in the window that were not ok")
    T_world_reflector: PoseModel | None = None
    position_m: Vector3 | None = None
    std_position_m: float = Field(0.0, ge=0.0)
    std_rotation_rad: float = Field(0.0, ge=0.0)
    t_first_s: float | None = None
    t_last_s: float | None = None

    @classmethod
    def from_samples(cls, samples: Sequence[TrackerSample]) -> TrackerMeasurement:
        """Average the ok samples of one target; status is the last failure when none is ok."""
        if not samples:
            raise ValueError("a measurement needs at least one sample")
        target, mode = samples[0].target, samples[0].mode
        mixed = {(s.target, s.mode) for s in samples} - {(target, mode)}
        if mixed:
            raise ValueError(f"samples mix targets or modes: {sorted({(target, mode), *mixed})}")
        good = [s for s in samples if s.status == "ok"]
        rejected = len(samples) - len(good)
        if not good:
            status = samples[-1].status
            return cls(target=target, mode=mode, status=status, n=0, n_rejected=rejected)
        positions = np.array([s.position for s in good], dtype=float)
        n = len(good)
        dof = max(n - 1, 1)
        mean_position = positions.mean(axis=0)
        std_position = math.sqrt(float(np.sum((positions - mean_position) ** 2)) / dof)
        common = {
            "target": target,
            "mode": mode,
            "n": n,
            "n_rejected": rejected,
            "t_first_s": good[0].t_s,
            "t_last_s": good[-1].t_s,
            "std_position_m": std_position if n > 1 else 0.0,
        }
        if mode == "3dof":
            return cls(position_m=tuple(float(v) for v in mean_position), **common)
        poses = [s.T_world_reflector.to_pose() for s in good if s.T_world_reflector is not None]
        mean = mean_pose(poses)
        rotations = Rotation.from_matrix(np.stack([p.rotation_matrix for p in poses]))
        angles = (rotations * mean.rotation.inv()).magnitude()
        std_rotation = math.sqrt(float(np.sum(angles**2)) / dof) if n > 1 else 0.0
        return cls(
            T_world_reflector=PoseModel.from_pose(mean), std_rotation_rad=std_rotation, **common
        )

    def pose(self) -> Pose:
        """The mean as a `Pose` (6DOF only)."""
        if self.T_world_reflector is None:
            raise ValueError(
                f"measurement of {self.target!r} ({self.mode}, status {self.status}) has no pose"
            )
        return self.T_world_reflector.to_pose()


class SelectTarget(Message):
    """Command ``select_target``: track another reflector or SMR."""

    target: Name


class TrackerUncertainty(Message):
    """The answer to ``uncertainty``: the tracker's stated measurement model (`cell.uncertainty`).

    A real driver states its datasheet; the simulated tracker states the model it samples.
    The controller carries it to U(P) at the controlled point and chooses its averaging
    window from the spectrum.
    """

    uncertainty: TrackerModel
