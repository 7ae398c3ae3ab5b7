"""devices.sim.robot: what the simulated controller does and reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cell.geometry import Pose, pose_error
from cell.kinematics import JointLimitError, KinematicsError, UnreachableError
from devices.sim.robot import FINE_BAND_RAD, TICK_S, RobotBusyError, SimRobot
from devices.sim.robot_errors import RobotErrorParams

TOOL_DOWN = (0.0, 1.0, 0.0, 0.0)
A = Pose.from_quat([1.1, 0.3, 1.3], TOOL_DOWN)
B = Pose.from_quat([1.1, -0.3, 1.2], TOOL_DOWN)


def run(robot: SimRobot, limit_s: float = 30.0) -> None:
    end = robot.time_s + limit_s
    while robot.moving or not robot.settled:
        assert robot.time_s < end, robot.motion
        robot.step()


def at(target: Pose, seed: int = 0, params: RobotErrorParams | None = None) -> SimRobot:
    robot = SimRobot(params, seed=seed)
    robot.move_j(target, speed_fraction=1.0)
    run(robot)
    return robot


def test_reports_the_nominal_pose_of_its_encoders_never_the_truth():
    robot = at(A)
    reported = robot.reported_flange_pose()
    assert_allclose(reported.matrix, robot.nominal.forward_matrix(robot.joints_rad))
    assert pose_error(reported, A).position_m < 5e-6  # at the fine point, within the servo band
    truth = pose_error(reported, robot.true_flange_pose())
    assert 1e-4 < truth.position_m < 3e-3  # the true robot is off by the order of a millimetre
    assert_allclose(
        robot.true_flange_pose().position,
        robot.true_arm.forward_matrix(robot.true_joints_rad)[:3, 3],
        atol=5e-4,  # the rest is the mounting's tilt
    )


def test_move_l_keeps_the_flange_on_the_line():
    robot = at(A)
    robot.move_l(B, speed_mps=0.2)
    direction = (B.position - A.position) / np.linalg.norm(B.position - A.position)
    worst = 0.0
    while robot.moving:
        robot.step()
        p = robot.reported_flange_pose().position - A.position
        worst = max(worst, float(np.linalg.norm(p - (p @ direction) * direction)))
        setpoint = Pose.from_matrix_unchecked(robot.nominal.forward_matrix(robot.setpoint_rad))
        progress = robot.motion.progress
        assert setpoint.isclose(interpolate_ab(progress), 1e-9, 1e-9)
    assert worst < 5e-6  # the servo lags along the path, not across it


def interpolate_ab(s: float) -> Pose:
    from cell.geometry import interpolate

    return interpolate(A, B, min(max(s, 0.0), 1.0))


def test_fine_point_is_done_only_after_settling():
    robot = at(A)
    robot.move_l(B, speed_mps=0.5)
    phases = []
    while robot.motion.phase != "done":
        robot.step()
        if not phases or phases[-1] != robot.motion.phase:
            phases.append(robot.motion.phase)
    assert phases == ["moving", "settling", "done"]
    assert robot.settled
    assert np.max(np.abs(robot.joints_rad - robot.setpoint_rad)) <= FINE_BAND_RAD
    assert robot.motion.finished_s == pytest.approx(robot.time_s)


def test_zone_motion_is_done_early_and_the_next_one_queues():
    robot = at(A)
    robot.move_l(B, speed_mps=0.5, zone_m=0.05)
    while robot.motion.phase == "moving":
        robot.step()
    assert robot.motion.phase == "done"
    assert robot.moving  # done, but the set-point is still on its way
    remaining = np.linalg.norm(robot.nominal.forward_matrix(robot.setpoint_rad)[:3, 3] - B.position)
    assert remaining <= 0.05 + 1e-9
    robot.move_l(A, speed_mps=0.5)  # queued behind the zone motion
    with pytest.raises(RobotBusyError, match="executing a MoveL"):
        robot.move_l(B, speed_mps=0.5)
    run(robot)
    assert pose_error(robot.reported_flange_pose(), A).position_m < 5e-6


def test_a_new_fine_motion_while_moving_is_refused():
    robot = at(A)
    robot.move_l(B, speed_mps=0.1)
    robot.step(0.1)
    with pytest.raises(RobotBusyError, match="wait until it is done or stop"):
        robot.move_j(A)


def test_stop_decelerates_on_the_path_and_reports_stopped():
    robot = at(A)
    robot.move_l(B, speed_mps=0.1, accel_mps2=0.5)
    robot.step(1.0)
    before = robot.nominal.forward_matrix(robot.setpoint_rad)[:3, 3]
    robot.stop()
    assert robot.motion.phase == "stopping"
    run(robot)
    assert robot.motion.phase == "stopped"
    after = robot.nominal.forward_matrix(robot.setpoint_rad)[:3, 3]
    travelled = float(np.linalg.norm(after - before))
    assert travelled == pytest.approx(0.1**2 / (2 * 0.5), abs=2e-3)  # v²/2a along the line
    assert robot.motion.progress < 1.0
    robot.move_l(B, speed_mps=0.2)  # and it takes the next command from there
    run(robot)
    assert robot.motion.phase == "done"


def test_kinematic_errors_come_before_anything_moves():
    robot = at(A)
    setpoint = robot.setpoint_rad
    with pytest.raises(UnreachableError, match="reach"):
        robot.move_l(Pose.from_quat([2.6, 0.0, 1.0], TOOL_DOWN), speed_mps=0.1)
    with pytest.raises(UnreachableError, match="out of reach"):
        robot.move_j(Pose.from_quat([2.6, 0.0, 1.0], TOOL_DOWN))
    with pytest.raises(JointLimitError, match=r"axis 5 would be at 130\.000°"):
        robot.move_j(np.radians([0, 0, 0, 0, 130, 0]))
    assert not robot.moving
    assert_allclose(robot.setpoint_rad, setpoint)
    with pytest.raises(ValueError, match="zone_m must be ≥ 0"):
        robot.move_l(B, speed_mps=0.1, zone_m=-1.0)
    with pytest.raises(ValueError, match="speed_mps must be a positive number"):
        robot.move_l(B, speed_mps=0.0)


def test_axes_never_exceed_their_speed():
    robot = SimRobot()
    robot.move_j(np.radians([120, 40, -30, 150, -80, 300]), speed_fraction=1.0)
    vmax = np.array(robot.params.max_speed_rad_s)
    previous = robot.setpoint_rad
    while robot.moving:
        robot.step()
        assert np.all(np.abs(robot.setpoint_rad - previous) <= vmax * TICK_S * (1 + 1e-9))
        previous = robot.setpoint_rad


def test_corrections_add_up_on_the_setpoint_as_rsi_does():
    robot = at(A)
    for _ in range(10):
        robot.add_correction(Pose.from_translation([1e-4, 0.0, 0.0]))
        robot.step()
    run(robot)
    moved = robot.reported_flange_pose().position - A.position
    assert_allclose(moved, [1e-3, 0.0, 0.0], atol=5e-6)
    turn = Pose.from_rotvec([0, 0, 0], [0.0, 0.0, 1e-3])
    robot.add_correction(turn)
    run(robot)
    rotation = pose_error(robot.reported_flange_pose(), A).rotation_rad
    assert rotation == pytest.approx(1e-3, abs=2e-5)
    with pytest.raises(ValueError, match="exceeds the 1 mm / 2 mrad"):
        robot.add_correction(Pose.from_translation([2e-3, 0.0, 0.0]))


def test_corrections_during_motion_offset_the_path_and_end_with_it():
    robot = at(A)
    robot.move_l(B, speed_mps=0.2)
    robot.step(0.5)
    robot.add_correction(Pose.from_translation([0.0, 0.0, 5e-4]))
    run(robot)
    # The motion ends 0.5 mm above B, and that is where the next motion starts from.
    above_B = B.position + np.array([0.0, 0.0, 5e-4])
    assert_allclose(robot.reported_flange_pose().position, above_B, atol=5e-6)
    robot.move_l(A, speed_mps=0.2)
    run(robot)
    assert pose_error(robot.reported_flange_pose(), A).position_m < 5e-6


def test_correction_out_of_reach_is_refused_at_rest():
    far = Pose.from_quat([1.62, 0.0, 0.68 + 0.14], (0.5, 0.5, 0.5, 0.5))
    robot = SimRobot()
    robot.move_j(far)
    run(robot)
    step = Pose.from_translation([1e-3, 0.0, 0.0])
    accepted = 0
    while accepted < 1000:  # a metre in millimetre steps: it must run out of reach
        if not _accepts(robot, step):
            break
        accepted += 1
    assert 0 < accepted < 1000
    with pytest.raises(KinematicsError, match="out of the IRB4400's reach"):
        robot.add_correction(step)


def _accepts(robot: SimRobot, correction: Pose) -> bool:
    try:
        robot.add_correction(correction)
    except KinematicsError:
        return False
    return True


def test_external_wrench_deflects_the_truth_through_the_compliance():
    robot = at(A)
    robot.step(1.0)  # let the servo come fully to rest
    before_true, before_reported = robot.true_flange_pose(), robot.reported_flange_pose()
    force = np.array([0.0, 150.0, -300.0])
    robot.set_external_wrench(force)
    robot.step(0.1)  # the structure deflects within a few ticks
    moved = robot.true_flange_pose().position - before_true.position
    # Oracle: δq = K⁻¹·Jᵀ·W on the true arm, and the mounting's tilt θ = (p × f) / k.
    q = robot.true_joints_rad
    J = robot.true_arm.jacobian(q)
    dq = J.T @ np.r_[force, 0, 0, 0] / np.array(robot.params.stiffness_Nm_per_rad)
    p = robot.true_flange_pose().position
    tilt = np.cross(p, force) / robot.params.mounting_stiffness_Nm_per_rad
    tilt[2] = 0.0
    expected = J[:3] @ dq + np.cross(tilt, p)
    assert np.linalg.norm(moved) > 5e-5
    assert_allclose(moved, expected, atol=0.03 * np.linalg.norm(expected))
    assert robot.reported_flange_pose().isclose(before_reported, 1e-12, 1e-12)  # stiff servo


def test_payload_adds_sag():
    light, heavy = at(A), SimRobot()
    heavy.set_payload(60.0, [0.0, 0.0, 0.2])
    heavy.move_j(A, speed_fraction=1.0)
    run(heavy)
    drop = light.true_flange_pose().position[2] - heavy.true_flange_pose().position[2]
    assert drop > 1e-4
    with pytest.raises(ValueError, match="payload needs mass_kg"):
        heavy.set_payload(-1.0)


def test_soft_servo_ramps_in_half_a_second_and_lets_the_encoders_see_the_load():
    robot = at(A)
    robot.set_external_wrench([0.0, 100.0, 0.0])
    robot.step(0.1)
    stiff = robot.joints_rad
    robot.soft_servo({1: 70, 2: 100, 3: 100, 4: 100, 5: 100, 6: 100})  # thesis app. A
    robot.step(0.25)
    assert_allclose(robot.softness_percent, [35, 50, 50, 50, 50, 50], atol=1.0)
    robot.step(0.5)
    assert_allclose(robot.softness_percent, [70, 100, 100, 100, 100, 100])
    robot.step(0.2)
    pushed = robot.reported_flange_pose().position - A.position
    assert pushed[1] > 1e-4  # the soft axes give way to 100 N along +y, and the encoders see it
    assert np.max(np.abs(robot.joints_rad - stiff)) > 1e-5
    robot.soft_servo_off()
    robot.step(1.0)
    assert_allclose(robot.joints_rad, stiff, atol=1e-9)
    with pytest.raises(ValueError, match=r"axis must be 1\.\.6"):
        robot.soft_servo({7: 50})


def test_same_seed_same_trajectory_bit_for_bit_and_seeds_differ():
    def trajectory(seed: int) -> np.ndarray:
        robot = SimRobot(seed=seed)
        robot.set_payload(10.0, [0, 0, 0.1])
        robot.move_j(A, speed_fraction=0.8)
        out = []
        while robot.moving:
            robot.step()
            out.append(robot.true_flange_pose().matrix)
        robot.move_l(B, speed_mps=0.3, zone_m=0.01)
        robot.move_l(A, speed_mps=0.3)  # queued behind the fly-by point
        while robot.moving or not robot.settled:
            robot.step()
            out.append(robot.true_flange_pose().matrix)
        return np.array(out)

    first, again, other = trajectory(5), trajectory(5), trajectory(6)
    assert first.shape == again.shape
    assert np.array_equal(first, again)
    assert not np.allclose(first, other[: len(first)], atol=1e-6)


def test_steps_of_any_length_tick_every_4_ms():
    fine, coarse = SimRobot(seed=1), SimRobot(seed=1)
    for robot in (fine, coarse):
        robot.move_j(A)
    for _ in range(400):
        fine.step(0.001)
    for _ in range(100):
        coarse.step(0.004)
    assert fine.time_s == pytest.approx(coarse.time_s)
    assert np.array_equal(fine.true_flange_pose().matrix, coarse.true_flange_pose().matrix)
    odd = SimRobot(seed=1)
    odd.move_j(A)
    for _ in range(160):
        odd.step(0.0025)  # 0.4 s in steps that straddle ticks
    assert np.array_equal(odd.true_flange_pose().matrix, coarse.true_flange_pose().matrix)
    with pytest.raises(ValueError, match="dt_s must be a finite time"):
        odd.step(-1.0)


def test_home_and_validation():
    robot = SimRobot()
    assert_allclose(robot.joints_rad, [0, 0, 0, 0, math.radians(30), 0])
    assert robot.settled
    assert not robot.moving
    assert robot.motion is None
    with pytest.raises(JointLimitError):
        SimRobot(joints_rad=np.radians([170, 0, 0, 0, 0, 0]))
    with pytest.raises(TypeError, match="must be a Pose"):
        robot.move_l(np.eye(4), speed_mps=0.1)  # type: ignore[arg-type]


def test_a_correction_that_leaves_the_reach_in_motion_stops_the_robot_with_a_fault():
    robot = at(A)
    robot.move_l(Pose.from_quat([1.5, 0.0, 1.0], TOOL_DOWN), speed_mps=0.05)
    outward = Pose.from_translation([1e-3, 0.0, 0.0])
    for _ in range(2000):
        robot.add_correction(outward)  # the set-point runs 0.25 m/s outward until out of reach
        robot.step()
        if robot.fault is not None:
            break
    assert robot.fault is not None
    assert "set-point correction stopped the robot" in robot.fault
    assert "reach" in robot.fault
    assert robot.motion.phase == "stopped"
    assert robot.motion.fault == robot.fault
    assert not robot.moving
    robot.move_j(A)  # a new command is accepted and clears the fault
    assert robot.fault is None
    run(robot)
