"""cell.compensation against thesis chapter 4: the law, its gain, saturation and the loop."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
import pytransform3d.transformations as pt
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.compensation import (
    CompensationLoop,
    Correction,
    DivergenceDetector,
    LoopConfig,
    LoopStatus,
    OscillationDetector,
    accepts,
    apply_correction,
    compensation_step,
    correction_about_point,
    error_pose,
    saturate_correction,
    scale_correction,
    steer_pose,
)
from cell.geometry import Pose, pose_error
from cell.uncertainty import PointUncertainty

seeds = st.integers(0, 2**32 - 1)
stable_gains = st.floats(0.05, 1.95)
unlimited = {"max_position_m": 1e3, "max_rotation_rad": 10.0}


def random_pose(rng: np.random.Generator, scale_m: float = 3.0) -> Pose:
    return Pose(Rotation.random(random_state=rng), rng.uniform(-scale_m, scale_m, 3))


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def small_pose(rng: np.random.Generator, position_m: float, angle_rad: float) -> Pose:
    """A random offset with translation up to ``position_m`` and angle up to ``angle_rad``."""
    return Pose.from_rotvec(
        unit(rng) * rng.uniform(0, position_m), unit(rng) * rng.uniform(0, angle_rad)
    )


def closed_loop(
    reference: Pose,
    robot: Callable[[Pose], Pose],
    reported: Pose,
    steps: int,
    step: Callable[[Pose, Pose, Pose], Pose],
) -> list[Pose]:
    """Run the loop of thesis fig. 4.3: the robot goes where commanded (f = 1), is measured
    as ``robot(reported)``, and the law gives the next command. Returns L per iteration."""
    measured = [robot(reported)]
    for _ in range(steps):
        reported = step(reference, measured[-1], reported)
        measured.append(robot(reported))
    return measured


def gain_step(gain: float, **limits: float) -> Callable[[Pose, Pose, Pose], Pose]:
    return lambda b, l_, r: compensation_step(b, l_, r, gain, **limits).steer


def unchecked_gain_step(gain: float) -> Callable[[Pose, Pose, Pose], Pose]:
    """The same step built from the pure pieces, which accept any K."""

    def step(b: Pose, l_: Pose, r: Pose) -> Pose:
        return apply_correction(
            r, scale_correction(correction_about_point(r, steer_pose(b, l_, r)), gain)
        )

    return step


# -- the gain-1 law ----------------------------------------------------------------------
def test_v_and_s_are_eqs_4_11_and_4_12():
    rng = np.random.default_rng(0)
    for _ in range(20):
        b, l_, r = random_pose(rng), random_pose(rng), random_pose(rng)
        v = error_pose(b, l_)
        assert_allclose(v.matrix, pt.concat(pt.invert_transform(l_.matrix), b.matrix), atol=1e-12)
        s = steer_pose(b, l_, r)
        assert_allclose(s.matrix, (b @ l_.inv() @ r).matrix, atol=1e-12)
        assert_allclose(s.matrix, (v @ r).matrix, atol=1e-12)
        step = compensation_step(b, l_, r, 1.0, **unlimited)
        assert step.steer.isclose(s, 1e-12, 1e-12)
        assert not step.position_saturated
        assert not step.rotation_saturated


def test_translation_only_law_is_eq_4_3():
    b, l_, r = (
        Pose.from_translation(p) for p in ([1.0, 2.0, 3.0], [1.1, 2.2, 2.9], [0.5, 0.0, 1.0])
    )
    assert_allclose(steer_pose(b, l_, r).position, [0.4, -0.2, 1.1], atol=1e-15)


def test_rotation_part_is_eq_4_10_and_the_step_is_taken_about_p():
    rng = np.random.default_rng(1)
    b, l_, r = random_pose(rng), random_pose(rng), random_pose(rng)
    c = correction_about_point(r, steer_pose(b, l_, r))
    delta = Rotation.from_rotvec(c.rotation_rad).as_matrix()
    assert_allclose(delta, b.rotation_matrix @ l_.rotation_matrix.T, atol=1e-12)  # ΔR = V.rot
    assert_allclose(apply_correction(r, c).matrix, steer_pose(b, l_, r).matrix, atol=1e-12)


@settings(max_examples=200)
@given(seeds)
def test_body_side_offset_lands_in_one_gain_1_step(seed):
    """A constant error between the robot's P and the true P (a wrong T_flange_P): L = R·E."""
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = small_pose(rng, position_m=0.05, angle_rad=0.2)
    start = reference @ small_pose(rng, position_m=0.01, angle_rad=0.05)
    measured = closed_loop(reference, lambda r: r @ offset, start, 1, gain_step(1.0, **unlimited))
    err = pose_error(reference, measured[1])
    assert err.position_m < 1e-9
    assert err.rotation_rad < 1e-9


@settings(max_examples=100)
@given(seeds)
def test_world_side_offset_converges_iteratively(seed):
    """A constant error of the robot's world (a wrong T_world_base): L = E·R. Not one step."""
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = small_pose(rng, position_m=2e-3, angle_rad=5e-3)
    start = offset.inv() @ reference  # the robot's own idea of B
    measured = closed_loop(reference, lambda r: offset @ r, start, 8, gain_step(1.0, **unlimited))
    errors = [pose_error(reference, m) for m in measured]
    assert errors[-1].position_m < 1e-10
    assert errors[-1].rotation_rad < 1e-10
    for before, after in itertools.pairwise(errors):  # contracts step by step
        assert after.position_m <= before.position_m + 1e-12
        assert after.rotation_rad <= before.rotation_rad + 1e-12


@settings(max_examples=200)
@given(seeds, stable_gains)
def test_rotation_error_contracts_by_exactly_one_minus_k(seed, gain):
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = Pose.from_rotvec([0, 0, 0], small_pose(rng, 0.0, 0.3).rotvec + 1e-3)
    measured = closed_loop(
        reference, lambda r: r @ offset, reference, 5, gain_step(gain, **unlimited)
    )
    angles = [pose_error(reference, m).rotation_rad for m in measured]
    for before, after in itertools.pairwise(angles):
        assert after == pytest.approx(abs(1 - gain) * before, rel=1e-6, abs=1e-13)


@settings(max_examples=200)
@given(seeds, st.floats(0.3, 1.7))
def test_position_converges_for_stable_gain(seed, gain):
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = small_pose(rng, position_m=0.1, angle_rad=0.05)
    measured = closed_loop(
        reference, lambda r: r @ offset, reference, 80, gain_step(gain, **unlimited)
    )
    first, last = pose_error(reference, measured[0]), pose_error(reference, measured[-1])
    assert last.position_m <= 1e-9 * max(first.position_m, 1e-3)
    assert last.rotation_rad <= 1e-9


@settings(max_examples=100)
@given(seeds, st.floats(0.05, 1.95))
def test_pure_translation_error_follows_the_pole_1_minus_k(seed, gain):
    """Thesis eq. 4.14: e_{k+1} = (1 − K)·e_k for the translation of a constant offset."""
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = Pose.from_translation(rng.normal(size=3) * 1e-3)
    measured = closed_loop(
        reference, lambda r: r @ offset, reference, 6, gain_step(gain, **unlimited)
    )
    residuals = [reference.position - m.position for m in measured]
    for before, after in itertools.pairwise(residuals):
        assert_allclose(after, (1 - gain) * before, atol=1e-13)


@settings(max_examples=100)
@given(seeds, st.one_of(st.floats(-1.0, -0.1), st.floats(2.1, 3.0)))
def test_gain_outside_0_2_makes_the_closed_loop_diverge(seed, gain):
    rng = np.random.default_rng(seed)
    reference = random_pose(rng)
    offset = Pose.from_translation(rng.normal(size=3) * 1e-3)
    measured = closed_loop(
        reference, lambda r: r @ offset, reference, 10, unchecked_gain_step(gain)
    )
    errors = [pose_error(reference, m).position_m for m in measured]
    assert errors[-1] == pytest.approx(abs(1 - gain) ** 10 * errors[0], rel=1e-6)
    assert errors[-1] > errors[0]
    rotation = Pose.from_rotvec([0, 0, 0], [0.0, 0.0, 1e-3])
    angles = [
        pose_error(reference, m).rotation_rad
        for m in closed_loop(
            reference, lambda r: r @ rotation, reference, 4, unchecked_gain_step(gain)
        )
    ]
    assert angles[-1] == pytest.approx(abs(1 - gain) ** 4 * angles[0], rel=1e-6)
    with pytest.raises(ValueError, match="outside 0 < K < 2"):
        compensation_step(reference, reference, reference, gain)
    with pytest.raises(ValueError, match="outside 0 < K < 2"):
        LoopConfig(gain=gain)


@pytest.mark.parametrize("gain", [0.0, 2.0, math.nan, math.inf])
def test_marginal_gains_are_refused(gain):
    with pytest.raises(ValueError, match=r"thesis eq\. 4\.14"):
        LoopConfig(gain=gain)


# -- frame invariance --------------------------------------------------------------------
@settings(max_examples=300)
@given(seeds, stable_gains, st.floats(1e-4, 5e-3), st.floats(1e-4, 2e-2))
def test_steer_and_metrics_are_invariant_under_change_of_world(seed, gain, max_p, max_r):
    rng = np.random.default_rng(seed)
    b = random_pose(rng)
    l_ = b @ small_pose(rng, 5e-3, 0.03)
    r = l_ @ small_pose(rng, 5e-3, 0.03)
    world = random_pose(rng, scale_m=50.0)
    here = compensation_step(b, l_, r, gain, max_p, max_r)
    there = compensation_step(world @ b, world @ l_, world @ r, gain, max_p, max_r)
    assert (world @ here.steer).isclose(there.steer, atol_m=1e-9, atol_rad=1e-9)
    assert (there.position_saturated, there.rotation_saturated) == (
        here.position_saturated,
        here.rotation_saturated,
    )
    assert there.correction.position_norm_m == pytest.approx(
        here.correction.position_norm_m, abs=1e-11
    )
    assert there.correction.angle_rad == pytest.approx(here.correction.angle_rad, abs=1e-11)
    before, after = pose_error(b, l_), pose_error(world @ b, world @ l_)
    assert after.position_m == pytest.approx(before.position_m, abs=1e-11)
    assert after.rotation_rad == pytest.approx(before.rotation_rad, abs=1e-11)
    loop_here, loop_there = CompensationLoop(b), CompensationLoop(world @ b)
    it_here, it_there = loop_here.update(l_, r, 0.0), loop_there.update(world @ l_, world @ r, 0.0)
    assert it_here.status == it_there.status
    if it_here.steer is not None:
        assert (world @ it_here.steer).isclose(it_there.steer, atol_m=1e-9, atol_rad=1e-9)


def test_norm_of_v_translation_is_not_a_metric():
    """Why ε_p is taken about P: ‖V.pos‖ changes with the world origin (docs/conventions.md)."""
    b = Pose.from_translation([4.0, 0.0, 0.0])
    l_ = Pose.from_rotvec([4.0, 0.0, 0.0], [0.0, 0.0, 5e-4])
    assert pose_error(b, l_).position_m == 0.0
    assert np.linalg.norm(error_pose(b, l_).position) == pytest.approx(4.0 * 5e-4, rel=1e-3)


# -- saturation --------------------------------------------------------------------------
def test_saturation_keeps_direction_and_reports_each_part():
    c = Correction(np.array([3e-3, 4e-3, 0.0]), np.array([0.0, 0.0, 0.002]))
    clamped, sat_p, sat_r = saturate_correction(c, 2e-3, 0.01)
    assert (sat_p, sat_r) == (True, False)
    assert_allclose(clamped.translation_m, [1.2e-3, 1.6e-3, 0.0])
    assert_allclose(clamped.rotation_rad, c.rotation_rad)
    clamped, sat_p, sat_r = saturate_correction(c, 1.0, 0.001)
    assert (sat_p, sat_r) == (False, True)
    assert_allclose(clamped.rotation_rad, [0.0, 0.0, 0.001])
    with pytest.raises(ValueError, match="must be positive"):
        saturate_correction(c, 0.0, 0.01)


def test_saturated_loop_still_converges_with_bounded_steps():
    rng = np.random.default_rng(2)
    reference = random_pose(rng)
    offset = Pose.from_rotvec([0.006, -0.008, 0.0], [0.0, 0.03, 0.0])  # 10 mm, 0.03 rad
    loop = CompensationLoop(reference, LoopConfig(max_iterations=30))
    reported = reference
    while loop.status is LoopStatus.RUNNING:
        it = loop.update(reported @ offset, reported, elapsed_s=0.5 * len(loop.iterations))
        if it.steer is not None:
            assert it.step_position_m <= 2e-3 + 1e-15
            assert it.step_rotation_rad <= 0.01 + 1e-15
            reported = it.steer
    assert loop.status is LoopStatus.CONVERGED
    assert loop.iterations[0].position_saturated
    assert loop.iterations[0].rotation_saturated
    assert len(loop.iterations) >= 6  # 10 mm in steps of at most 2 mm, then the final check


# -- the loop --------------------------------------------------------------------------
def test_loop_converges_and_then_commands_nothing():
    rng = np.random.default_rng(3)
    reference = random_pose(rng)
    offset = small_pose(rng, 1e-3, 2e-3)
    loop = CompensationLoop(reference)
    first = loop.update(reference @ offset, reference, elapsed_s=0.0)
    assert first.status is LoopStatus.RUNNING
    assert first.index == 0
    assert first.error.isclose(error_pose(reference, reference @ offset))
    second = loop.update(first.steer @ offset, first.steer, elapsed_s=1.0)
    assert second.status is LoopStatus.CONVERGED
    assert second.steer is None
    assert second.position_error_m < 1e-9
    assert "within tolerance" in second.reason
    with pytest.raises(RuntimeError, match="already ended"):
        loop.update(reference, reference, elapsed_s=2.0)


def test_the_decision_rule_is_the_same_for_the_loop_and_a_single_measurement():
    error = pose_error(Pose.identity(), Pose.from_translation([20e-6, 0.0, 0.0]))
    u = PointUncertainty(
        position_m=40e-6, rotation_rad=1e-4, repeat_position_m=1e-6, range_m=4.0,
        lever_m=0.15, window_s=1.5, samples=150,
    )  # fmt: skip
    assert accepts(LoopConfig(), error, u)
    assert not accepts(LoopConfig(decision_rule="guarded"), error, u)
    assert not accepts(LoopConfig(decision_rule="guarded"), error, None)
    assert not accepts(LoopConfig(position_tolerance_m=10e-6), error, u)


def test_loop_stops_at_iteration_limit_and_timeout():
    reference = Pose.identity()
    stuck = Pose.from_translation([1e-3, 0.0, 0.0])  # the robot never moves
    loop = CompensationLoop(reference, LoopConfig(max_iterations=3, divergence_steps=10))
    statuses = [loop.update(stuck, reference, elapsed_s=k).status for k in range(4)]
    assert statuses == [LoopStatus.RUNNING] * 3 + [LoopStatus.ITERATION_LIMIT]
    assert "after 3 steps" in loop.iterations[-1].reason
    loop = CompensationLoop(reference, LoopConfig(timeout_s=2.0))
    assert loop.update(stuck, reference, elapsed_s=1.9).status is LoopStatus.RUNNING
    it = loop.update(stuck, reference, elapsed_s=2.0)
    assert it.status is LoopStatus.TIMEOUT
    assert it.steer is None


def test_elapsed_time_must_be_sane():
    loop = CompensationLoop(Pose.identity())
    stuck = Pose.from_translation([1e-3, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        loop.update(stuck, Pose.identity(), elapsed_s=math.nan)
    loop.update(stuck, Pose.identity(), elapsed_s=1.0)
    with pytest.raises(ValueError, match="went backwards"):
        loop.update(stuck, Pose.identity(), elapsed_s=0.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position_tolerance_m": 0.0}, "greater than 0"),
        ({"max_iterations": 0}, "greater than or equal to 1"),
        ({"divergence_steps": 1}, "greater than or equal to 2"),
        ({"bogus": 1}, "Extra inputs"),
    ],
)
def test_config_refuses_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LoopConfig(**kwargs)


def measure(rng: np.random.Generator, true: Pose, sigma_m: float, sigma_rad: float) -> Pose:
    """A tracker reading of P: white noise on the position and on the rotation about P."""
    rotation = Rotation.from_rotvec(rng.normal(0, sigma_rad, 3)) * true.rotation
    return Pose(rotation, true.position + rng.normal(0, sigma_m, 3))


def run_noisy_loop(
    rng: np.random.Generator,
    config: LoopConfig,
    motion_gain: float,
    sigma_m: float,
    sigma_rad: float,
) -> CompensationLoop:
    """A robot whose true P is off by a body-side offset and which moves ``motion_gain``
    times the commanded relative motion; the tracker adds white noise to L."""
    reference = random_pose(rng)
    offset = Pose.from_rotvec(unit(rng) * 1e-3, unit(rng) * 2e-3)  # 20 a_p and 4 a_r
    reported = reference
    loop = CompensationLoop(reference, config)
    while loop.status is LoopStatus.RUNNING:
        measured = measure(rng, reported @ offset, sigma_m, sigma_rad)
        it = loop.update(measured, reported, elapsed_s=0.5 * len(loop.iterations))
        if it.steer is not None:
            move = correction_about_point(reported, it.steer)
            reported = apply_correction(reported, scale_correction(move, motion_gain))
    return loop


# LTD800 static accuracy, 2σ (thesis table 5.5): ±10 ppm of the distance per coordinate,
# so σ = 20 µm at 4 m; orientation ±0.02°, so σ = 0.01° per axis.
LTD800_SIGMA_M, LTD800_SIGMA_RAD = 20e-6, math.radians(0.01)


@pytest.mark.parametrize("motion_gain", [2.5, 3.0, -0.5])
def test_divergence_is_detected_when_the_robot_moves_wrongly(motion_gain):
    """A robot that moves 2.5 or 3 × what it is told (a scaling fault), or the wrong way."""
    rng = np.random.default_rng(4)
    config = LoopConfig(max_iterations=50, timeout_s=1e3)
    for _ in range(20):
        loop = run_noisy_loop(rng, config, motion_gain, LTD800_SIGMA_M, LTD800_SIGMA_RAD)
        assert loop.status is LoopStatus.DIVERGED
        assert len(loop.iterations) <= 8
        assert "grew in each of the last 3 steps" in loop.iterations[-1].reason


def test_noisy_convergence_never_declares_divergence():
    """Unaveraged LTD800 noise at 4 m against the thesis tolerances."""
    rng = np.random.default_rng(5)
    config = LoopConfig(max_iterations=100, timeout_s=1e3)
    statuses = [
        run_noisy_loop(rng, config, 1.0, LTD800_SIGMA_M, LTD800_SIGMA_RAD).status
        for _ in range(300)
    ]
    assert set(statuses) == {LoopStatus.CONVERGED}


def hovering_errors(rng: np.random.Generator, sigma: float, steps: int) -> np.ndarray:
    """ε of a K = 1 loop that never stops, driven only by white measurement noise of σ
    per coordinate: each step corrects by the noise it measured (fig. 4.3 with n = 0)."""
    noise = rng.normal(0.0, sigma, (steps + 1, 3))
    return np.linalg.norm(noise[1:] - noise[:-1], axis=1)  # e_k = n_k − n_{k−1}


@pytest.mark.parametrize("sigma_over_tolerance", [0.2, 0.4])
def test_detector_ignores_noise_hovering_at_tolerance(sigma_over_tolerance):
    rng = np.random.default_rng(6)
    errors = hovering_errors(rng, sigma_over_tolerance * 50e-6, 100_000)
    assert 0.2 * 50e-6 < np.median(errors) < 2.0 * 50e-6  # it does hover at the tolerance
    detector = DivergenceDetector(50e-6)
    assert not any(detector.update(float(e)) for e in errors)
    naive = DivergenceDetector(50e-6, excess=0.0)  # three rises alone are not enough
    if sigma_over_tolerance == 0.4:
        assert any(naive.update(float(e)) for e in errors)


@pytest.mark.parametrize(("start", "factor"), [(1e-3, 1.2), (60e-6, 1.5), (60e-6, 3.0)])
def test_detector_fires_on_geometric_growth_within_a_few_steps(start, factor):
    detector = DivergenceDetector(50e-6)
    fired = [detector.update(start * factor**k) for k in range(12)]
    first = fired.index(True)
    assert first <= 8
    assert all(fired[first:])


def test_detector_refuses_bad_rules():
    with pytest.raises(ValueError, match="tolerance > 0"):
        DivergenceDetector(0.0)


# -- oscillation and the decision rule ---------------------------------------------------------
def run_overshooting_loop(
    rng: np.random.Generator, motion_gain: float, offset: Pose, config: LoopConfig
) -> CompensationLoop:
    """A robot that moves ``motion_gain`` × the commanded relative motion, from a world-side
    error ``offset`` (the hexapod's 3.7 mm and 5 mrad of thesis 8.2), measured with noise."""
    reference = random_pose(rng)
    reported = offset @ reference
    loop = CompensationLoop(reference, config)
    while loop.status is LoopStatus.RUNNING:
        measured = measure(rng, reported, LTD800_SIGMA_M / 3, LTD800_SIGMA_RAD / 3)
        it = loop.update(measured, reported, elapsed_s=0.5 * len(loop.iterations))
        if it.steer is not None:
            move = correction_about_point(reported, it.steer)
            reported = apply_correction(reported, scale_correction(move, motion_gain))
    return loop


HEXAPOD_OFFSET = Pose.from_rotvec([2.2e-3, -2.5e-3, 1.8e-3], [3e-3, 0.0, 4e-3])


@pytest.mark.parametrize("motion_gain", [2.2, 3.0])
def test_an_oscillating_loop_is_declared_diverged_within_a_few_steps(motion_gain):
    """Under the 2 mm / 0.01 rad saturation a 3× overshoot swings at a constant amplitude
    (+3.8, −2.2, +3.8 mm); it never grows three times in a row, so only the oscillation rule
    catches it. A 2.2× overshoot grows to the saturation first."""
    rng = np.random.default_rng(11)
    config = LoopConfig(max_iterations=30, timeout_s=1e3)
    for _ in range(30):
        loop = run_overshooting_loop(rng, motion_gain, HEXAPOD_OFFSET, config)
        assert loop.status is LoopStatus.DIVERGED, loop.iterations[-1].reason
        assert len(loop.iterations) <= 6
        if motion_gain == 3.0:
            assert "swung from side to side" in loop.iterations[-1].reason


@pytest.mark.parametrize("motion_gain", [1.0, 1.5, 1.8])
def test_an_overshoot_that_decays_converges(motion_gain):
    rng = np.random.default_rng(12)
    config = LoopConfig(max_iterations=200, timeout_s=1e3)
    for _ in range(30):
        loop = run_overshooting_loop(rng, motion_gain, HEXAPOD_OFFSET, config)
        assert loop.status is LoopStatus.CONVERGED, loop.iterations[-1].reason


@pytest.mark.parametrize("sigma_over_tolerance", [0.2, 0.4, 0.6])
def test_oscillation_rule_ignores_noise_at_the_floor(sigma_over_tolerance):
    """A K = 1 loop hovering on white noise reverses half the time; it never oscillates."""
    rng = np.random.default_rng(13)
    noise = rng.normal(0.0, sigma_over_tolerance * 50e-6, (100_001, 3))
    errors = noise[1:] - noise[:-1]
    detector = OscillationDetector(50e-6)
    reversals = np.mean(np.sum(errors[1:] * errors[:-1], axis=1) < 0.0)
    assert reversals > 0.5  # the sign does change, all the time
    assert not any(detector.update(e) for e in errors)


def test_oscillation_rule_needs_sustained_reversals():
    detector = OscillationDetector(50e-6, steps=3)
    swing = [
        np.array([s * a, 0.0, 0.0])
        for s, a in zip([1, -1, 1, -1, 1], [3.7e-3, 2.3e-3] * 3, strict=False)
    ]
    fired = [detector.update(e) for e in swing]
    assert fired == [False, False, False, True, True]
    decaying = OscillationDetector(50e-6)  # an effective gain of 1.95: slow, but it shrinks
    assert not any(decaying.update(np.array([(-0.95) ** k * 2e-3, 0.0, 0.0])) for k in range(40))
    with pytest.raises(ValueError, match="oscillation rule"):
        OscillationDetector(50e-6, steps=1)


def uncertainty_of(position_m: float, rotation_rad: float) -> PointUncertainty:
    return PointUncertainty(
        position_m=position_m,
        rotation_rad=rotation_rad,
        repeat_position_m=position_m / 2,
        repeat_rotation_rad=rotation_rad / 2,
        range_m=4.0,
        lever_m=0.15,
        window_s=1.5,
        samples=150,
    )


def test_guarded_acceptance_needs_the_uncertainty_inside_the_tolerance():
    """ε = 30 µm / 200 µrad with U = 30 µm / 200 µrad: simple accepts, guarded does not."""
    reference = Pose.identity()
    measured = Pose.from_rotvec([30e-6, 0.0, 0.0], [0.0, 200e-6, 0.0])
    u = uncertainty_of(30e-6, 200e-6)
    simple = CompensationLoop(reference, LoopConfig())
    assert simple.update(measured, measured, 0.0, u).status is LoopStatus.CONVERGED
    guarded = CompensationLoop(reference, LoopConfig(decision_rule="guarded"))
    it = guarded.update(measured, measured, 0.0, u)
    assert it.status is LoopStatus.RUNNING
    assert it.uncertainty == u
    smaller = uncertainty_of(15e-6, 200e-6)
    done = guarded.update(measured, measured, 1.0, smaller)
    assert done.status is LoopStatus.CONVERGED
    assert "guarded" in done.reason
    with pytest.raises(ValueError, match="needs U"):
        CompensationLoop(reference, LoopConfig(decision_rule="guarded")).update(
            measured, measured, 0.0
        )
