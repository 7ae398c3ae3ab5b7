"""A polyline task's program on the simulated controller: the waypoints as a `ToolPath`
polyline, its corners blended by the task's zone, run at the feed without stopping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.correction import Program
from cell.geometry import Pose
from cell.kinematics import UnreachableError
from cell.path import ToolPath
from cell.tasks.polyline import PATH_ZONE_M
from devices.sim.robot import SimRobot

FEED = 1.72 / 60.0


def _arc(n: int = 21) -> list[Pose]:
    """Flange poses 3.5 mm apart on a circle of 0.8 m, turning 0.25° at each."""
    angles = np.linspace(math.radians(175.0), math.radians(180.0), n)
    return [
        Pose.from_quat([2.0 + 0.8 * math.cos(a), 0.8 * math.sin(a), 0.9], [0, 1, 0, 0])
        for a in angles
    ]


def _robot(start: Pose) -> SimRobot:
    probe = SimRobot(seed=2)
    return SimRobot(seed=2, joints_rad=probe.nominal.inverse(start, near=probe.joints_rad))


def _path(points: list[Pose]) -> ToolPath:
    return ToolPath.polyline([p.matrix for p in points], PATH_ZONE_M)


def test_path_runs_at_the_feed_through_every_point_without_stopping():
    points = _arc()
    robot = _robot(points[0])
    robot.move_path(_path(points), FEED, accel_mps2=2.0)
    setpoints, times = [], []
    while robot.moving:
        robot.step(0.004)
        setpoints.append(robot.nominal.forward(robot.setpoint_rad).position)
        times.append(robot.time_s)
    p = np.array(setpoints)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.004
    middle = speed[len(speed) // 10 : -len(speed) // 10]
    assert middle.min() > 0.98 * FEED  # no stop at any of the 19 inner points
    assert middle.max() < 1.02 * FEED
    # The correction's model of the program's time law (one trapezoid over the length,
    # 2 m/s²) is the controller's where it matters: the synchronisation on the pause and
    # the error at each point rest on it. (At the very end the controller creeps in over
    # the last 0.2 mm, some 25 ms longer than the trapezoid: beyond the machining part.)
    program = Program(np.array([q.position for q in points]), FEED, 2.0)
    t = np.array(times) - 0.004  # the first tick's set-point is the first step
    for k, point in enumerate(points[1:-1], start=1):  # passed within a micrometre
        i = int(np.argmin(np.linalg.norm(p - point.position, axis=1)))
        assert np.linalg.norm(p[i] - point.position) < FEED * 0.004
        assert t[i] == pytest.approx(program.point_times_s[k], abs=0.006)
    assert times[-1] == pytest.approx(program.duration_s, abs=0.04)


def test_path_is_refused_before_moving_when_out_of_reach():
    points = _arc()
    robot = _robot(points[0])
    far = Pose.from_quat([4.0, 0.0, 0.9], [0, 1, 0, 0])
    with pytest.raises(UnreachableError, match="path leaves"):
        robot.move_path(_path([*points[:5], far]), FEED)
    assert not robot.moving


def test_path_refuses_repeated_points():
    points = _arc()
    with pytest.raises(ValueError, match="polyline poses 2 and 3 are at the same point"):
        _path([points[0], points[1], points[1]])
