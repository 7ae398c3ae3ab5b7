"""The drill's feed, depth sensor, pressure foot and disturbance; the drill frame's holes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.geometry import Pose
from devices.sim.drill import DrilledHole, DrillFrame, DrillParams, Hole, SimDrill

DT = 0.004
P = DrillParams()


def run(drill: SimDrill, seconds: float, **inputs) -> list[np.ndarray]:
    out = []
    for _ in range(round(seconds / DT)):
        drill.step(DT, **inputs)
        out.append(drill.disturbance)
    return out


def test_the_self_feeding_drill_goes_through_3_mm_in_5_s_and_retracts() -> None:
    drill = SimDrill(seed=0)
    run(drill, 1.0, spindle_on=False, feed_on=True, compression_m=0.0)
    assert drill.travel_m == 0.0  # no feed without the spindle
    run(drill, 4.9, spindle_on=True, feed_on=True, compression_m=0.0)
    assert not drill.depth_reached
    run(drill, 0.2, spindle_on=True, feed_on=True, compression_m=0.0)
    assert drill.depth_reached
    assert drill.travel_m == pytest.approx(5.1 * P.feed_rate_mps, abs=1e-5)
    run(drill, 2.0, spindle_on=True, feed_on=False, compression_m=0.0)
    assert drill.travel_m == 0.0
    assert not drill.depth_reached


def test_the_pressure_foot_senses_pre_pressure_and_bottoms_out() -> None:
    drill = SimDrill()
    assert drill.foot_force_N(0.5e-3) == pytest.approx(50.0)
    assert drill.foot_force_N(5e-3) == pytest.approx(P.foot_stiffness_N_per_m * P.foot_stroke_m)
    assert drill.foot_force_N(-1e-3) == 0.0
    drill.step(DT, spindle_on=False, feed_on=False, compression_m=0.2e-3)
    assert not drill.pre_pressure
    drill.step(DT, spindle_on=False, feed_on=False, compression_m=0.3e-3)
    assert drill.pre_pressure


def test_the_feed_disturbs_the_tool_only_while_it_cuts() -> None:
    drill = SimDrill(seed=2)
    idle = run(drill, 1.0, spindle_on=False, feed_on=False, compression_m=0.0)
    np.testing.assert_array_equal(idle[-1], 0.0)
    cutting = run(drill, 4.5, spindle_on=True, feed_on=True, compression_m=0.0)
    assert 0.1e-3 < np.abs(cutting[-1][:3]).max() < 0.3e-3
    assert math.radians(0.03) < np.abs(cutting[-1][3:]).max() < math.radians(0.09)
    assert cutting[-1][2] < 0.0  # the thrust pushes the machine back, against the feed
    after = run(drill, 3.0, spindle_on=False, feed_on=False, compression_m=0.0)
    assert np.abs(after[-1]).max() < 0.01 * np.abs(cutting[-1]).max()


def test_with_pre_pressure_the_tip_holds_while_the_machine_chatters() -> None:
    drill = SimDrill(seed=2)
    pressed = run(drill, 4.0, spindle_on=True, feed_on=True, compression_m=0.5e-3)
    assert np.abs(np.array(pressed)[:, :3]).max() > 20e-6  # it vibrates
    np.testing.assert_allclose(drill.tip_offset(), P.tip_slip_fraction * pressed[-1][:3])
    free = SimDrill(seed=2)
    run(free, 4.0, spindle_on=True, feed_on=True, compression_m=0.0)
    np.testing.assert_array_equal(free.tip_offset(), free.disturbance[:3])


def test_the_same_seed_drills_the_same_hole() -> None:
    a = run(SimDrill(seed=9), 3.0, spindle_on=True, feed_on=True, compression_m=0.0)
    b = run(SimDrill(seed=9), 3.0, spindle_on=True, feed_on=True, compression_m=0.0)
    c = run(SimDrill(seed=10), 3.0, spindle_on=True, feed_on=True, compression_m=0.0)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_the_drill_frame_maps_world_points_and_finds_the_planned_hole() -> None:
    T_world_capto = Pose.from_euler_zyx([4.0, 0.0, -0.4], 0.0, 0.0, math.pi)
    T_capto_frame = Pose.from_translation([0.05, 0.02, 0.01])
    holes = [Hole("h1", 0.05, 0.05), Hole("h2", 0.10, 0.05)]
    frame = DrillFrame("frame-1", T_world_capto, T_capto_frame, holes)
    p = frame.T_world_frame.apply([0.051, 0.05, 0.0])
    np.testing.assert_allclose(frame.to_frame(p), [0.051, 0.05, 0.0], atol=1e-12)
    assert frame.nearest_hole((0.051, 0.05)).id == "h1"
    assert frame.nearest_hole((0.3, 0.3)) is None
    with pytest.raises(ValueError, match="unique"):
        DrillFrame("f", T_world_capto, T_capto_frame, [holes[0], holes[0]])
    drilled = DrilledHole(
        hole_id="h1",
        planned_xy_m=(0.05, 0.05),
        entry_xy_m=(0.0503, 0.05),
        exit_xy_m=(0.0501, 0.05),
        pre_pressure=False,
        t_start_s=19.0,
        t_end_s=24.0,
    )
    assert drilled.entry_error_m == pytest.approx(0.3e-3)
    assert drilled.exit_error_m == pytest.approx(0.1e-3)
    assert drilled.position_error_m == pytest.approx(0.2e-3)
    stray = DrilledHole(
        hole_id=None,
        planned_xy_m=None,
        entry_xy_m=(0.3, 0.3),
        exit_xy_m=(0.3, 0.3),
        pre_pressure=False,
        t_start_s=0.0,
        t_end_s=1.0,
    )
    assert stray.position_error_m is None
