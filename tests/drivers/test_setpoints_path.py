"""The streaming drivers' path: the set-point runs through every waypoint at the feed."""

from __future__ import annotations

import numpy as np
import pytest

from cell.geometry import Pose
from cell.kinematics import irb4400
from devices.robot.setpoints import Limits, SetpointStream

FEED = 1.72 / 60.0


def _stream(start: Pose) -> SetpointStream:
    return SetpointStream(irb4400(), 0.004, Limits(1e-3, 2e-3, 5e-3, 1e-2), start.matrix)


def test_the_path_passes_every_waypoint_at_the_feed_without_stopping():
    points = [Pose.from_quat([1.2, y, 0.9], [0, 1, 0, 0]) for y in np.linspace(0.1, -0.1, 9)]
    arm = irb4400()
    stream = _stream(points[0])
    stream.start(
        stream.plan_path([p.matrix for p in points[1:]], FEED, 2.0, None, arm.inverse(points[0]))
    )
    sent = []
    while stream.moving:
        sent.append(stream.step()[:3, 3].copy())
    sent = np.array(sent)
    speed = np.linalg.norm(np.diff(sent, axis=0), axis=1) / 0.004
    assert speed[10:-10] == pytest.approx(FEED, rel=1e-6)  # no stop at the 7 inner points
    for point in points[1:]:
        assert np.linalg.norm(sent - point.position, axis=1).min() < FEED * 0.004
    assert len(sent) * 0.004 == pytest.approx(0.2 / FEED + FEED / 2.0, abs=0.01)


def test_a_path_refuses_a_repeated_point():
    start = Pose.from_quat([1.2, 0.0, 0.9], [0, 1, 0, 0])
    stream = _stream(start)
    with pytest.raises(ValueError, match="path point 1 is where point 0"):
        stream.plan_path([start.matrix], FEED, 2.0, None, irb4400().inverse(start))
