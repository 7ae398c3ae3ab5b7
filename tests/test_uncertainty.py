"""U(P) against Monte-Carlo oracles: the simulated tracker itself, and its vibration process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.celldesc import load_cell
from cell.geometry import Pose, mean_pose
from cell.uncertainty import (
    DATASHEETS,
    LTD800,
    TrackerModel,
    choose_window,
    datasheet,
    point_uncertainty,
    vibration_autocorrelation,
    window_variance_ratio,
)
from devices.sim.noise import ColouredNoise
from devices.sim.tracker import ION as SIM_ION
from devices.sim.tracker import LTD800 as SIM_LTD800
from devices.sim.tracker import SimTracker, uncertainty_model


def capto_at_hexapod_reference() -> tuple[Pose, Pose]:
    """T_world_reflector (on c2) and T_reflector_capto with the chuck's capto at the
    hexapod's reference of tasks/hexapod.xml, the default cell's nominal relations."""
    cell = load_cell()
    mounts = cell.robot.mounts
    T_flange_reflector = mounts["c2"].to_pose() @ cell.tracker.reflector_adapter.to_pose()
    T_flange_capto = mounts["chuck"].to_pose() @ cell.robot.chuck_capto.to_pose()
    T_reflector_capto = T_flange_reflector.inv() @ T_flange_capto
    T_world_capto = Pose.from_euler_zyx([4.003, 0.3525, -0.288], 3.151593, -0.004, 0.006)
    return T_world_capto @ T_reflector_capto.inv(), T_reflector_capto


def sessions(T_world_reflector: Pose, window_s: float, count: int, first_seed: int = 0):
    """Window means of ``count`` tracker sessions (one seed each: a new bias)."""
    n = round(window_s * 100.0)
    means = []
    for seed in range(first_seed, first_seed + count):
        tracker = SimTracker(SIM_LTD800, seed=seed)
        poses = [tracker.sample(i * 0.01, T_world_reflector).pose for i in range(n)]
        means.append(mean_pose(poses))
    return means


def two_sigma_worst(samples: np.ndarray) -> float:
    cov = np.cov(samples.T)
    return 2.0 * math.sqrt(float(np.linalg.eigvalsh(cov)[-1]))


def test_the_simulated_tracker_states_the_model_it_samples():
    stated = uncertainty_model(SIM_LTD800)
    assert stated.model_dump(exclude={"source"}) == LTD800.model_dump(exclude={"source"})
    assert uncertainty_model(SIM_ION).model_dump(exclude={"source"}) == DATASHEETS[
        "ION"
    ].model_dump(exclude={"source"})


def test_window_variance_ratio_against_the_vibration_process():
    """The exact sum against window means of the sampled process (devices.sim.noise)."""
    rng = np.random.default_rng(0)
    channels = 4000
    for window_s in (0.1, 0.5, 1.5, 3.0):
        noise = ColouredNoise(0.4, 0.4, channels, rng)
        n = round(window_s * 100)
        total = np.zeros(channels)
        for _ in range(n):
            total += noise.advance(0.01)
        measured = float(np.var(total / n))
        predicted = window_variance_ratio(window_s, 0.4, 0.4, 100.0)
        assert measured == pytest.approx(predicted, rel=0.08), window_s


def test_window_variance_ratio_limits():
    assert window_variance_ratio(0.01, 0.4, 0.4, 100.0) == 1.0  # one sample
    # Long windows average like white noise of the process's integral time scale 2ζ/ω.
    long = window_variance_ratio(60.0, 0.4, 0.4, 100.0)
    assert long == pytest.approx(4 * 0.4 / (2 * math.pi * 0.4) / 60.0, rel=0.03)
    assert vibration_autocorrelation(0.0, 0.4, 0.4) == pytest.approx(1.0)
    for damping in (1.0, 2.0):
        assert vibration_autocorrelation(0.0, 0.4, damping) == pytest.approx(1.0)
        assert 0.0 < window_variance_ratio(3.0, 0.4, damping, 100.0) < 1.0
    with pytest.raises(ValueError, match="positive"):
        window_variance_ratio(0.0, 0.4, 0.4, 100.0)


def test_the_window_halves_the_vibration_variance():
    window = choose_window(LTD800)
    assert window == pytest.approx(1.5)
    ratio = window_variance_ratio(window, 0.4, 0.4, 100.0)
    shorter = window_variance_ratio(window - 0.1, 0.4, 0.4, 100.0)
    assert ratio <= 0.5 < shorter


@pytest.mark.parametrize("window_s", [0.5, 1.5])
def test_U_at_the_capto_against_the_simulated_tracker(window_s):
    """U(P) at the hexapod's reference: 2σ of P over 300 sessions of the simulated LTD800."""
    T_world_reflector, T_reflector_capto = capto_at_hexapod_reference()
    predicted = point_uncertainty(LTD800, T_world_reflector, T_reflector_capto, window_s)
    means = sessions(T_world_reflector, window_s, 300)
    truth = T_world_reflector @ T_reflector_capto
    dp = np.array([(m @ T_reflector_capto).position - truth.position for m in means])
    dr = np.array(
        [
            Pose.from_matrix_unchecked((m @ T_reflector_capto).matrix @ truth.inv().matrix).rotvec
            for m in means
        ]
    )
    # 300 sessions estimate a σ to about ±4 % (1σ); the worst-direction eigenvalue of an
    # estimated covariance is biased up by about as much.
    assert two_sigma_worst(dp) == pytest.approx(predicted.position_m, rel=0.12)
    assert two_sigma_worst(dr) == pytest.approx(predicted.rotation_rad, rel=0.12)
    assert predicted.lever_m == pytest.approx(0.152, abs=0.002)
    assert predicted.range_m == pytest.approx(3.96, abs=0.01)


def test_repeatability_against_windows_of_one_session():
    """The part of U that varies: many windows of a few sessions, each session's mean removed."""
    T_world_reflector, T_reflector_capto = capto_at_hexapod_reference()
    window_s = 0.5
    predicted = point_uncertainty(LTD800, T_world_reflector, T_reflector_capto, window_s)
    truth = T_world_reflector @ T_reflector_capto
    n = round(window_s * 100)
    deviations_p, deviations_r = [], []
    for seed in range(6):
        tracker = SimTracker(SIM_LTD800, seed=100 + seed)
        t, windows = 0.0, []
        for _ in range(60):
            poses = []
            for _ in range(n):
                poses.append(tracker.sample(t, T_world_reflector).pose)
                t += 0.01
            t += 2.0  # windows 2.5 s apart, as the loop's are
            windows.append(mean_pose(poses) @ T_reflector_capto)
        p = np.array([w.position - truth.position for w in windows])
        r = np.array(
            [Pose.from_matrix_unchecked(w.matrix @ truth.inv().matrix).rotvec for w in windows]
        )
        deviations_p.append(p - p.mean(axis=0))
        deviations_r.append(r - r.mean(axis=0))
    p_all, r_all = np.concatenate(deviations_p), np.concatenate(deviations_r)
    assert two_sigma_worst(p_all) == pytest.approx(predicted.repeat_position_m, rel=0.15)
    assert two_sigma_worst(r_all) == pytest.approx(predicted.repeat_rotation_rad, rel=0.15)
    assert predicted.repeat_position_m < predicted.position_m


def test_bias_does_not_average_out():
    T_world_reflector, T_reflector_capto = capto_at_hexapod_reference()
    short = point_uncertainty(LTD800, T_world_reflector, T_reflector_capto, 0.5)
    long = point_uncertainty(LTD800, T_world_reflector, T_reflector_capto, 60.0)
    assert long.repeat_position_m < 0.3 * short.repeat_position_m
    # the bias alone: 81.5 % of the position variance, 55 % of the orientation's
    floor = 2 * math.sqrt(0.55) * math.radians(0.0095)
    assert long.rotation_rad == pytest.approx(floor, rel=0.02)
    assert long.position_m > 0.8 * short.position_m


def test_lever_and_range_scale_U():
    model = LTD800
    at_4m = Pose.from_translation([4.0, 0.0, 0.0])
    at_8m = Pose.from_translation([8.0, 0.0, 0.0])
    none = Pose.identity()
    u4 = point_uncertainty(model, at_4m, none, 0.01)
    u8 = point_uncertainty(model, at_8m, none, 0.01)
    # A single sample, no lever: 2σ of a lateral coordinate, 4.75 ppm of the range.
    assert u4.position_m == pytest.approx(2 * 4.75e-6 * 4.0, rel=1e-6)
    assert u8.position_m == pytest.approx(2 * u4.position_m, rel=1e-6)
    lever = Pose.from_translation([0.0, 0.0, 0.2])
    u_lever = point_uncertainty(model, at_4m, lever, 0.01)
    angle = 2 * math.radians(0.0095) * 0.2
    assert u_lever.position_m == pytest.approx(math.hypot(u4.position_m, angle), rel=1e-6)


def test_three_dof_tracker_has_no_orientation():
    u = point_uncertainty(datasheet("ION"), Pose.from_translation([4, 0, 0]), Pose.identity(), 1)
    assert u.rotation_rad is None
    assert u.repeat_rotation_rad is None
    assert u.position_m > 0.0


def test_models_refuse_bad_input():
    with pytest.raises(ValueError, match="sum"):
        TrackerModel.model_validate(LTD800.model_dump() | {"position_split": (0.5, 0.5, 0.5)})
    with pytest.raises(ValueError, match="orientation"):
        TrackerModel.model_validate(LTD800.model_dump() | {"orientation_sigma_rad": None})
    with pytest.raises(ValueError, match="known"):
        datasheet("AT960")
    with pytest.raises(ValueError, match="origin"):
        point_uncertainty(LTD800, Pose.identity(), Pose.identity(), 1.0)
