"""cell.controller.calibration_poses: spread, reachable, facing the tracker, enough for the fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell.calibration import co_optimise
from cell.celldesc import load_cell
from cell.controller.calibration_poses import (
    JOINT_MARGIN_RAD,
    MAX_INCIDENCE_RAD,
    CalibrationPoseError,
    calibration_poses,
    fibonacci_directions,
    incidence_rad,
)
from cell.geometry import Pose
from cell.kinematics import irb4400

CELL = load_cell()
ARM = irb4400()
T_WORLD_BASE = CELL.robot.base.to_pose()
T_FLANGE_C2 = CELL.robot.mounts["c2"].to_pose()
ADAPTER = CELL.tracker.reflector_adapter.to_pose()
CENTRE = Pose.from_quat([4.0, -0.1, -0.25], [0.0, 0.0, 0.70710678, -0.70710678])


def poses(count: int = 24, seed: int = 0, centre: Pose = CENTRE, **kw: float) -> list[Pose]:
    return calibration_poses(
        centre,
        count,
        spread_m=kw.get("spread_m", 0.25),
        tilt_rad=kw.get("tilt_rad", math.radians(17.0)),
        seed=seed,
        T_world_base=T_WORLD_BASE,
        T_flange_mount=T_FLANGE_C2,
        T_mount_reflector=ADAPTER,
        inverse=ARM.inverse,
        q_min=ARM.q_min,
        q_max=ARM.q_max,
    )


def test_fibonacci_directions_are_unit_and_spread() -> None:
    d = fibonacci_directions(50)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=0.03)


def test_poses_are_seeded_reachable_and_face_the_tracker() -> None:
    found = poses()
    assert len(found) == 24
    again = poses()
    assert all(a.isclose(b) for a, b in zip(found, again, strict=True))
    assert not poses(seed=1)[0].isclose(found[0])
    T_base_world, T_c2_flange = T_WORLD_BASE.inv(), T_FLANGE_C2.inv()
    for pose in found:
        assert incidence_rad(pose @ ADAPTER) <= MAX_INCIDENCE_RAD
        q = ARM.inverse(T_base_world @ pose @ T_c2_flange)
        assert np.all(q >= ARM.q_min + JOINT_MARGIN_RAD - 1e-12)
        assert np.all(q <= ARM.q_max - JOINT_MARGIN_RAD + 1e-12)
        offset = pose.position - CENTRE.position
        assert np.all(np.abs(offset) <= 0.25 + 1e-12)
        turn = Rotation.from_matrix(pose.rotation_matrix @ CENTRE.rotation_matrix.T).magnitude()
        assert turn <= math.radians(17.0) + 1e-9


def test_the_poses_turn_about_every_axis() -> None:
    found = poses()
    rotvecs = np.array(
        [
            Rotation.from_matrix(p.rotation_matrix @ CENTRE.rotation_matrix.T).as_rotvec()
            for p in found
        ]
    )
    spread = np.linalg.svd(rotvecs, compute_uv=False) / math.sqrt(len(found))
    assert spread[2] > math.radians(4.0)  # the weakest axis still turns several degrees


def test_the_co_optimisation_recovers_the_truth_from_them() -> None:
    found = poses()
    truth_base = T_WORLD_BASE @ Pose.from_rotvec([0.004, -0.003, 0.002], [0.002, -0.003, 0.001])
    truth_reflector = T_FLANGE_C2 @ ADAPTER @ Pose.from_rotvec([3e-4, 0.0, -2e-4], [0.0, 1e-3, 0.0])
    flange = [T_WORLD_BASE.inv() @ p @ T_FLANGE_C2.inv() for p in found]
    measured = [truth_base @ f @ truth_reflector for f in flange]
    fit = co_optimise(flange, measured, initial=(T_WORLD_BASE, T_FLANGE_C2 @ ADAPTER))
    assert fit.T_world_base.isclose(truth_base, atol_m=1e-9, atol_rad=1e-9)
    assert fit.T_flange_reflector.isclose(truth_reflector, atol_m=1e-9, atol_rad=1e-9)


def test_an_unreachable_centre_is_refused_with_the_reason() -> None:
    far = Pose.from_translation([-1.5, 0.0, 0.0]) @ CENTRE  # 4.2 m from the robot's base
    with pytest.raises(CalibrationPoseError, match=r"found only 0 of 6 .* out of reach"):
        poses(6, centre=far)
    with pytest.raises(ValueError, match="at least 3 poses"):
        poses(2)
