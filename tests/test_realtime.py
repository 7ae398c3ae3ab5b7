"""The real-time law (Bath seed 5.1, 5.2, 9): dead band, PD and saturation, path error and
its cut-in, the clamped s, automatic speed control, the measurement's age, hold and stop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.realtime import (
    Cycle,
    LoopState,
    Measurement,
    PathCompensation,
    RealtimeConfig,
    align,
    path_error,
    speed_override,
)

TICK = 0.004


def flange_at(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def law(config: RealtimeConfig | None = None, **kwargs) -> PathCompensation:
    """World = base, target at the flange: the estimate A is the planned flange position.
    One cycle at rest before t = 0, so that a sample at 0 has a cycle interval to fall in."""
    loop = PathCompensation(config or RealtimeConfig(**kwargs), np.eye(4), np.eye(4))
    loop.step(Cycle(-TICK, flange_at([0.0, 0.0, 0.0])))
    return loop


def step(loop: PathCompensation, t: float, planned, measured=None, stamp=None):
    if measured is not None:
        loop.observe(Measurement(t if stamp is None else stamp, np.asarray(measured, float)))
    return loop.step(Cycle(t, flange_at(planned)))


# -- the geometry of eqs. 8-13 -------------------------------------------------------------------
def test_path_error_is_the_perpendicular_from_the_measurement_to_the_motion():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a0, direction = rng.normal(size=3), rng.normal(size=3)
        a1 = a0 + 1e-4 * direction
        s_true = rng.uniform(0.05, 0.95)
        off = np.cross(direction, rng.normal(size=3)) * 1e-5  # perpendicular to the motion
        B = a0 + s_true * (a1 - a0) + off
        error, s = path_error(a0, a1, B)
        assert s == pytest.approx(s_true, abs=1e-9)
        assert_allclose(error, -off, atol=1e-15)  # b' = C − B
        assert float(error @ (a1 - a0)) == pytest.approx(0.0, abs=1e-18)


@pytest.mark.parametrize(("along", "clamped"), [(-3.0, 0.0), (4.0, 1.0)])
def test_s_is_clamped_to_the_cycle(along, clamped):
    """Seed 5.2: 0 < s < 1; beyond the cycle's segment C stays at its end."""
    a0, a1 = np.zeros(3), np.array([1e-4, 0.0, 0.0])
    B = np.array([along * 1e-4, 2e-5, 0.0])
    error, s = path_error(a0, a1, B)
    assert s == clamped
    assert_allclose(error, a0 + clamped * (a1 - a0) - B, atol=1e-15)


def test_path_error_refuses_a_standstill():
    with pytest.raises(ValueError, match="motion vector"):
        path_error(np.zeros(3), np.zeros(3), np.ones(3))


def test_align_finds_the_cycle_interval():
    times = np.array([0.0, 0.004, 0.008, 0.012])
    assert align(times, 0.006) == (2, pytest.approx(0.5))
    assert align(times, -0.001) is None
    assert align(times, 0.020) == (3, 1.0)


# -- dead band, gains, saturation -------------------------------------------------------------
def test_dead_band_commands_nothing_below_it_and_the_error_above():
    loop = law(dead_band_m=20e-6, kp=0.5, kd=0.0)
    out = step(loop, 0.0, [0, 0, 0], measured=[15e-6, 0, 0])
    out = step(loop, TICK, [0, 0, 0], measured=[15e-6, 0, 0])
    assert out.in_dead_band
    assert_allclose(out.translation_m, 0.0)
    out = step(loop, 2 * TICK, [0, 0, 0], measured=[30e-6, 0, 0])
    assert not out.in_dead_band
    # b = A − B = −30 µm in x; half of it is corrected
    assert_allclose(out.translation_m, [-15e-6, 0, 0], atol=1e-12)


def test_release_holds_the_correction_on_below_the_band_until_the_release():
    loop = law(dead_band_m=20e-6, release_m=5e-6, kp=0.5, kd=0.0)
    step(loop, 0.0, [0, 0, 0])
    out = step(loop, TICK, [0, 0, 0], measured=[30e-6, 0, 0])
    assert not out.in_dead_band
    out = step(loop, 2 * TICK, [0, 0, 0], measured=[10e-6, 0, 0])  # inside the band, above 5
    assert not out.in_dead_band
    assert_allclose(out.translation_m, [-20e-6, 0, 0], atol=1e-12)
    out = step(loop, 3 * TICK, [0, 0, 0], measured=[4e-6, 0, 0])
    assert out.in_dead_band
    out = step(loop, 4 * TICK, [0, 0, 0], measured=[10e-6, 0, 0])  # released: the band again
    assert out.in_dead_band


def test_corrections_accumulate_like_integral_action():
    """Seed 5.1: the offsets add up, so a constant robot error is driven to zero."""
    loop = law(dead_band_m=0.0, kp=0.3, kd=0.0, max_step_m=1.0)
    error = np.array([200e-6, -100e-6, 50e-6])  # the robot stands this far off its plan
    correction = np.zeros(3)
    for k in range(80):
        out = step(loop, k * TICK, [0, 0, 0], measured=error + correction)
        correction = out.translation_m
    assert_allclose(correction, -error, atol=1e-9)


def test_derivative_acts_on_the_change_of_the_error():
    loop = law(dead_band_m=0.0, kp=0.0, kd=0.5, max_step_m=1.0)
    step(loop, 0.0, [0, 0, 0], measured=[50e-6, 0, 0])
    out = step(loop, TICK, [0, 0, 0], measured=[80e-6, 0, 0])
    assert_allclose(out.translation_m, [-0.5 * 30e-6, 0, 0], atol=1e-12)


def test_saturation_bounds_each_step_and_the_total():
    loop = law(dead_band_m=0.0, kp=1.0, kd=0.0, max_step_m=10e-6, max_correction_m=25e-6)
    step(loop, 0.0, [0, 0, 0])
    out = step(loop, TICK, [0, 0, 0], measured=[0, 1e-3, 0])
    assert out.saturated
    assert_allclose(out.translation_m, [0, -10e-6, 0], atol=1e-15)
    for k in range(2, 6):
        out = step(loop, k * TICK, [0, 0, 0], measured=[0, 1e-3, 0])
    assert np.linalg.norm(out.translation_m) == pytest.approx(25e-6)


# -- position error, path error and the cut-in -----------------------------------------------
def moving(loop: PathCompensation, speed: float, lag_s: float, offset, cycles: int = 20):
    """The robot moves along x at ``speed``; the tracker sees it ``offset`` off its plan but
    stamps its samples ``lag_s`` early (the two clocks disagree, seed 5.2)."""
    out = None
    for k in range(cycles):
        t = k * TICK
        planned = [speed * t, 0.0, 0.0]
        measured = np.array([speed * t, 0.0, 0.0]) + offset
        out = step(loop, t, planned, measured=measured, stamp=t - lag_s)
    return out


def test_path_error_ignores_the_jitter_along_the_motion_and_position_error_does_not():
    offset = np.array([0.0, 30e-6, 0.0])
    kwargs = {"dead_band_m": 0.0, "kp": 0.0, "kd": 0.0}
    position = moving(law(mode="position", **kwargs), 0.05, 0.001, offset)
    path = moving(law(mode="path", **kwargs), 0.05, 0.001, offset)
    # 1 ms of clock error at 50 mm/s is 50 µm along x in the position error: the plan
    # 1 ms before the sample's true instant lies behind the robot, b = A − B
    assert position.error_m[0] == pytest.approx(-50e-6, rel=1e-6)
    assert path.path_mode
    assert not position.path_mode
    assert_allclose(path.error_m, [0.0, -30e-6, 0.0], atol=1e-12)


def test_below_the_cut_in_speed_the_law_falls_back_to_position_error():
    offset = np.array([0.0, 30e-6, 0.0])
    out = moving(law(mode="path", dead_band_m=0.0, kp=0.0, kd=0.0), 0.5e-3, 0.0, offset)
    assert not out.path_mode  # 0.5 mm/s is below the 1 mm/s cut-in
    out = moving(law(mode="path", dead_band_m=0.0, kp=0.0, kd=0.0), 2e-3, 0.0, offset)
    assert out.path_mode


def test_a_measurement_is_compared_with_the_estimate_at_its_own_instant():
    """A sample 8 ms old is held against where the plan was 8 ms ago, not now."""
    loop = law(mode="position", dead_band_m=0.0, kp=0.0, kd=0.0)
    for k in range(5):
        out = step(loop, k * TICK, [0.1 * k * TICK, 0, 0])
    t_sample = 2 * TICK
    out = step(
        loop, 5 * TICK, [0.1 * 5 * TICK, 0, 0], measured=[0.1 * t_sample, 0, 0], stamp=t_sample
    )
    assert_allclose(out.error_m, 0.0, atol=1e-15)
    assert out.age_s == pytest.approx(3 * TICK)


def test_measurements_from_the_future_or_repeated_are_dropped():
    loop = law(dead_band_m=0.0)
    loop.observe(Measurement(0.5, np.zeros(3)))  # far beyond the newest cycle: clocks disagree
    out = loop.step(Cycle(TICK, flange_at([0, 0, 0])))
    assert out.rejected == 1
    assert out.measurements == 0


# -- automatic speed control (seed 9) -------------------------------------------------------
def test_speed_override_drops_at_once_and_ramps_up_by_a_quarter_percent_a_cycle():
    config = RealtimeConfig(asc=True)
    assert speed_override(1.0, 50e-6, config) == pytest.approx(0.5)  # 100 µm: all the speed
    assert speed_override(1.0, 500e-6, config) == pytest.approx(0.2)  # the 20 % floor
    assert speed_override(0.2, 0.0, config) == pytest.approx(0.2025)
    override, cycles = 0.2, 0
    while override < 1.0:
        override = speed_override(override, 0.0, config)
        cycles += 1
    assert cycles in (320, 321)  # 80 % at 0.25 % a cycle: 1.28 s (floats: one more)


def test_the_loop_lowers_the_override_on_a_large_path_error():
    loop = law(asc=True, dead_band_m=0.0)
    out = moving(loop, 0.02, 0.0, np.array([0.0, 80e-6, 0.0]), cycles=3)
    assert out.override == pytest.approx(0.2, abs=0.05)
    assert law(asc=False).override == 1.0


# -- stale measurements -------------------------------------------------------------------------
def test_a_stale_measurement_holds_the_correction_then_stops():
    loop = law(dead_band_m=0.0, kp=0.5, hold_after_s=0.02, stop_after_s=0.1)
    out = step(loop, 0.0, [0, 0, 0], measured=[100e-6, 0, 0])
    held = out.translation_m.copy()
    states = []
    for k in range(1, 40):
        out = step(loop, k * TICK, [0, 0, 0])
        states.append(out.state)
        assert_allclose(out.translation_m, held)  # held, never grows on old data
    assert LoopState.ACTIVE not in states[5:]
    assert LoopState.HOLD in states
    assert states[-1] is LoopState.STOP
    first_stop = states.index(LoopState.STOP) + 1
    assert (first_stop - 1) * TICK <= 0.1 < (first_stop + 1) * TICK
    # a new measurement does not undo the stop: it is latched until reset
    out = step(loop, 41 * TICK, [0, 0, 0], measured=[0, 0, 0])
    assert out.state is LoopState.STOP
    loop.reset()
    assert loop.state is LoopState.WAITING


def test_before_any_measurement_the_loop_waits_and_commands_nothing():
    loop = law()
    for k in range(100):
        out = step(loop, k * TICK, [0, 0, 0])
    assert out.state is LoopState.WAITING
    assert_allclose(out.translation_m, 0.0)


# -- frames and orientation ---------------------------------------------------------------------
def test_measurements_are_taken_into_the_base_and_the_target_offset_applied():
    rng = np.random.default_rng(3)
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T_world_base[:3, 3] = rng.normal(size=3)
    T_flange_target = np.eye(4)
    T_flange_target[:3, 3] = [0.0, -0.06, 0.2]
    loop = PathCompensation(
        RealtimeConfig(mode="position", dead_band_m=0.0, kp=0.0),
        np.linalg.inv(T_world_base),
        T_flange_target,
    )
    T_base_flange = np.eye(4)
    T_base_flange[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T_base_flange[:3, 3] = [1.1, 0.2, 1.0]
    error = np.array([1e-5, -2e-5, 3e-5])
    target_base = (T_base_flange @ T_flange_target)[:3, 3]
    measured_world = T_world_base[:3, :3] @ (target_base - error) + T_world_base[:3, 3]
    loop.step(Cycle(0.0, T_base_flange))
    loop.observe(Measurement(0.004, measured_world))
    out = loop.step(Cycle(0.004, T_base_flange))
    assert_allclose(out.error_m, error, atol=1e-12)


def test_orientation_is_corrected_about_the_target_point():
    """6DOF: a rotation error is corrected, and the flange moves so that the target stays."""
    T_flange_target = np.eye(4)
    T_flange_target[:3, 3] = [0.0, 0.0, 0.3]
    config = RealtimeConfig(
        mode="position",
        rotation=True,
        dead_band_m=0.0,
        dead_band_rad=0.0,
        kp=0.0,
        kp_rotation=1.0,
        max_step_rad=1.0,
    )
    loop = PathCompensation(config, np.eye(4), T_flange_target)
    tilt = Rotation.from_rotvec([0.0, 1e-3, 0.0]).as_matrix()  # the reflector seen turned
    loop.step(Cycle(0.0, np.eye(4)))
    loop.observe(Measurement(0.004, T_flange_target[:3, 3].copy(), tilt))
    out = loop.step(Cycle(0.004, np.eye(4)))
    assert_allclose(out.rotation_rad, [0.0, -1e-3, 0.0], atol=1e-12)
    R = Rotation.from_rotvec(out.rotation_rad).as_matrix()
    moved_target = R @ T_flange_target[:3, 3] + out.translation_m
    assert_allclose(moved_target, T_flange_target[:3, 3], atol=1e-12)  # turned about it


def test_cycle_times_must_increase():
    loop = law()
    step(loop, 0.0, [0, 0, 0])
    with pytest.raises(ValueError, match="backwards"):
        step(loop, 0.0, [0, 0, 0])


def test_config_refuses_unstable_gains():
    with pytest.raises(ValueError, match="kp"):
        RealtimeConfig(kp=2.5)
    assert math.isclose(RealtimeConfig().dead_band_m, 20e-6)
