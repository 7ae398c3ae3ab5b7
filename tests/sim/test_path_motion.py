"""A continuous path: MoveL through a polyline at the feed, without stopping at its points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.correction import Program
from cell.geometry import Pose
from cell.kinematics import UnreachableError
from devices.sim.robot import SimRobot

FEED = 1.72 / 60.0


def _arc(n: int = 21) -> list[Pose]:
    angles = np.linspace(math.radians(170.0), math.radians(190.0), n)
    return [
        Pose.from_quat([2.0 + 0.8 * math.cos(a), 0.8 * math.sin(a), 0.9], [0, 1, 0, 0])
        for a in angles
    ]


def _robot(start: Pose) -> SimRobot:
    probe = SimRobot(seed=2)
    return SimRobot(seed=2, joints_rad=probe.nominal.inverse(start, near=probe.joints_rad))


def test_path_runs_at_the_feed_through_every_point_without_stopping():
    points = _arc()
    robot = _robot(points[0])
    robot.move_path(points[1:], FEED)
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
    # The program's time law (one trapezoid over the length, 2 m/s²) is the controller's.
    program = Program(np.array([q.position for q in points]), FEED, 2.0)
    assert times[-1] == pytest.approx(program.duration_s, abs=0.01)
    for point in points[5:-1:5]:
        assert np.min(np.linalg.norm(p - point.position, axis=1)) < 0.2e-3


def test_path_is_refused_before_moving_when_out_of_reach():
    points = _arc()
    robot = _robot(points[0])
    far = Pose.from_quat([4.0, 0.0, 0.9], [0, 1, 0, 0])
    with pytest.raises(UnreachableError, match="path leaves"):
        robot.move_path([*points[1:5], far], FEED)
    assert not robot.moving


def test_path_refuses_repeated_points():
    points = _arc()
    robot = _robot(points[0])
    with pytest.raises(ValueError, match="path point 2 is where point 1"):
        robot.move_path([points[1], points[1]], FEED)
