"""The streaming drivers' path: the set-point stream runs a `ToolPath` at the feed through
every blended waypoint and along arcs, and refuses what it cannot run on one time law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.geometry import Pose
from cell.kinematics import irb4400
from cell.path import Arc, ToolPath
from devices.robot.setpoints import Limits, SetpointStream

FEED = 1.72 / 60.0
TOOL = Pose.from_translation([0.0, 0.0, 0.25]).matrix  # T_flange_tcp: a cutter 250 mm out


def _stream(start: Pose) -> SetpointStream:
    return SetpointStream(irb4400(), 0.004, Limits(1e-3, 2e-3, 5e-3, 1e-2), start.matrix)


def _run(stream: SetpointStream) -> np.ndarray:
    sent = []
    while stream.moving:
        sent.append((stream.step() @ TOOL)[:3, 3].copy())
    return np.array(sent)


def _tcp(y: float) -> np.ndarray:
    return Pose.from_quat([1.2, y, 0.65], [0, 1, 0, 0]).matrix  # the tool pointing down


def test_the_path_passes_every_waypoint_at_the_feed_without_stopping():
    points = [_tcp(y) for y in np.linspace(0.1, -0.1, 9)]
    for k in range(1, 8):  # a zig-zag of 1 mm, so that every inner point is a corner
        points[k][0, 3] += 1e-3 * (-1) ** k
    path = ToolPath.polyline(points, 0.5e-3)
    start = Pose.from_matrix(points[0] @ np.linalg.inv(TOOL))
    stream = _stream(start)
    stream.start(stream.plan_path(path, TOOL, FEED, 2.0, irb4400().inverse(start)))
    sent = _run(stream)
    speed = np.linalg.norm(np.diff(sent, axis=0), axis=1) / 0.004
    assert speed[10:-10] == pytest.approx(FEED, rel=1e-3)  # no stop at the 7 corners
    for point in points[1:]:
        assert np.linalg.norm(sent - point[:3, 3], axis=1).min() < 0.2e-3
    np.testing.assert_allclose(sent[-1], points[-1][:3, 3], atol=1e-9)


def test_an_arc_is_followed_at_the_feed():
    R = Pose.from_quat([0, 0, 0], [0, 1, 0, 0]).rotation_matrix
    centre = np.array([1.2, 0.0, 0.65])
    radial = np.array([0.05, 0.0, 0.0])
    arc = Arc(centre, centre + radial, np.array([0.0, 0.0, 1.0]), math.pi / 2)
    path = ToolPath.constant([arc], R)
    start = Pose.from_matrix(path.start_pose @ np.linalg.inv(TOOL))
    stream = _stream(start)
    stream.start(stream.plan_path(path, TOOL, FEED, 2.0, irb4400().inverse(start)))
    sent = _run(stream)
    np.testing.assert_allclose(np.linalg.norm(sent[:, :2] - centre[:2], axis=1), 0.05, atol=1e-9)
    assert len(sent) * 0.004 == pytest.approx(arc.length_m / FEED + FEED / 2.0, abs=0.01)


def test_a_path_refuses_an_unblended_corner_and_a_start_elsewhere():
    points = [_tcp(0.1), _tcp(0.0), Pose.from_quat([1.3, 0.0, 0.65], [0, 1, 0, 0]).matrix]
    start = Pose.from_matrix(points[0] @ np.linalg.inv(TOOL))
    q = irb4400().inverse(start)
    with pytest.raises(ValueError, match=r"turns a corner unblended 100\.0 mm along it"):
        _stream(start).plan_path(ToolPath.polyline(points), TOOL, FEED, 2.0, q)
    elsewhere = ToolPath.polyline([_tcp(0.05), _tcp(0.0)])
    with pytest.raises(ValueError, match=r"the path starts 50\.000 mm from where the tool"):
        _stream(start).plan_path(elsewhere, TOOL, FEED, 2.0, q)
