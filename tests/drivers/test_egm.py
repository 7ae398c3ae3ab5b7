"""The ABB EGM driver against an emulated controller over loopback UDP, cycle by cycle."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from devices.agent import DriverError
from devices.robot.driver import Correction
from devices.robot.driver_config import DriverConfigError
from devices.robot.egm import load_egm_settings, matrix_quaternion, quaternion_matrix
from tests.drivers.egm_setup import abb_files, controller_for, egm_driver


@pytest.fixture
def rig(tmp_path: Path):
    where = abb_files(tmp_path)
    driver = egm_driver(where)
    reports, events = [], []
    driver.open(reports.append, lambda level, text: events.append((level, text)))
    robot = controller_for(where, driver.address)
    yield driver, robot, reports, events
    driver.close()
    robot.stop()


def run_until(robot, done, cycles: int = 6000) -> int:
    for n in range(cycles):
        robot.step(wait_s=0.5)
        if done():
            return n
    raise AssertionError("not done in time")


def moving(driver, **kwargs):
    result: dict = {}

    def go() -> None:
        try:
            result["done"] = driver.move(**kwargs)
        except DriverError as exc:
            result["error"] = exc

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    return thread, result


def test_quaternions_are_scalar_first() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = Rotation.random(random_state=rng)
        x, y, z, w = R.as_quat()
        np.testing.assert_allclose(quaternion_matrix(w, x, y, z), R.as_matrix(), atol=1e-12)
        q = matrix_quaternion(R.as_matrix())
        assert q[0] >= 0
        np.testing.assert_allclose(np.abs(q), np.abs([w, x, y, z]), atol=1e-9)


def test_every_answer_carries_the_seqno_and_holds_without_a_command(rig) -> None:
    driver, robot, reports, _ = rig
    start = robot.plant.state()[0]
    for _ in range(100):
        cycle = robot.step(wait_s=0.5)
        assert cycle.answer_s is not None, robot.events
        assert cycle.planned is not None
    assert not robot.events
    np.testing.assert_allclose(robot.plant.state()[0][:3, 3], start[:3, 3], atol=1e-7)
    deadline = time.monotonic() + 2
    while driver.stats.answered < 100 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert driver.stats.answered == 100
    assert reports[-1].joints_rad == pytest.approx(tuple(robot.plant.robot.joints_rad))


def test_a_move_l_reaches_its_target_within_the_max_speed_deviation(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[0]
    target = T0.copy()
    target[:3, 3] += [0.04, 0.03, -0.02]
    target[:3, :3] = Rotation.from_rotvec([0.02, -0.01, 0.03]).as_matrix() @ T0[:3, :3]
    thread, result = moving(
        driver, kind="MoveL", T_base_flange=target, speed_mps=0.25, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    run_until(robot, lambda: not thread.is_alive())
    assert "done" in result, result
    T = robot.plant.state()[0]
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 30e-6
    assert not robot.events  # no MaxSpeedDeviation, seqno or message complaint


def test_a_move_j_reaches_its_target(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    arm = robot.plant.robot.nominal
    q = robot.plant.robot.joints_rad + np.radians([5, -3, 4, 10, -6, 8])
    target = arm.forward_matrix(q)
    thread, result = moving(
        driver, kind="MoveJ", T_base_flange=target, speed_mps=0.5, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    run_until(robot, lambda: not thread.is_alive())
    assert "done" in result, result
    np.testing.assert_allclose(robot.plant.robot.joints_rad, q, atol=2e-5)
    assert not robot.events


def test_the_cycle_handler_correction_is_bounded(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[1]
    driver.set_cycle_handler(lambda c: Correction(np.array([0.0, 0.0, 0.02]), np.zeros(3)))
    previous = None
    for _ in range(40):
        cycle = robot.step(wait_s=0.5)
        if previous is not None:
            assert np.linalg.norm(cycle.planned[:3, 3] - previous[:3, 3]) <= 0.8e-3 + 1e-9
        previous = cycle.planned
    T1 = robot.plant.state()[1]
    assert T1[2, 3] - T0[2, 3] == pytest.approx(0.005, abs=2e-6)  # 5 mm total, not 20


def test_when_the_driver_stops_answering_egm_times_out(rig) -> None:
    driver, robot, _, _ = rig
    for _ in range(5):
        robot.step(wait_s=0.5)
    driver.close()
    for _ in range(260):
        robot.step(wait_s=0.001)
        if robot.stopped:
            break
    assert robot.stopped is not None
    assert "timeout" in robot.stopped


def test_closing_holds_the_pose_until_egm_run_pose_converges(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    target = robot.plant.state()[0].copy()
    target[0, 3] += 0.01
    moving(
        driver, kind="MoveL", T_base_flange=target, speed_mps=0.05, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    for _ in range(20):
        robot.step(wait_s=0.5)
    closer = threading.Thread(target=driver.close, daemon=True)
    closer.start()
    run_until(robot, lambda: not closer.is_alive(), cycles=2000)
    last = robot.cycles[-30:]
    assert all(c.answer_s is not None for c in last[:10])  # it kept answering while stopping
    T = robot.plant.state()[0]
    assert robot._within(T, robot._reference)
    assert robot.stopped is None


def test_garbage_is_dropped_and_counted(rig) -> None:
    driver, robot, _, _ = rig
    for junk in (b"\xff\xff\xff", b"\x08\x01", b"", b"\x0a\x02\x18\x03"):
        robot.sock.sendto(junk, driver.address)
    robot.step(wait_s=0.5)
    deadline = time.monotonic() + 2
    while driver.stats.garbage < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert driver.stats.garbage == 4
    assert robot.step(wait_s=0.5).answer_s is not None


def test_the_shipped_guards_match_the_rapid_module() -> None:
    from devices.robot.egm import SHIPPED
    from tests.emulators.abb_egm import RapidGuards

    settings = load_egm_settings(SHIPPED / "egm.toml")
    guards = RapidGuards.read(SHIPPED / "CellEgm.mod")
    assert settings.cycle_s == guards.sample_s
    assert settings.comm_timeout_s == guards.comm_timeout_s
    assert settings.max_speed_deviation_deg_s == guards.max_speed_deg_s
    assert settings.settle.m == pytest.approx(guards.conv_mm * 1e-3)
    assert math.degrees(settings.settle.rad) == pytest.approx(guards.conv_deg)


def test_path_mode_refuses_motions_and_sends_path_corrections(tmp_path: Path) -> None:
    where = abb_files(tmp_path, **{"egm__toml": 'mode = "pose"||mode = "path"'})
    driver = egm_driver(where)
    driver.open(lambda r: None)
    robot = controller_for(where, driver.address)
    try:
        driver.set_cycle_handler(lambda c: Correction(np.array([0.0, 0.0, 0.001]), np.zeros(3)))
        for _ in range(10):
            cycle = robot.step(wait_s=0.5)
        assert cycle.path_corr is not None
        assert np.linalg.norm(cycle.path_corr) == pytest.approx(1.0, abs=1e-6)
        with pytest.raises(DriverError, match="path mode"):
            driver.move(
                "MoveL", np.eye(4), speed_mps=0.1, speed_rad_s=None, zone_m=None,
                configuration=None, deadline=None,
            )  # fmt: skip
    finally:
        driver.close()
        robot.stop()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"egm__toml": 'mode = "pose"||mode = "joint"'}, "pose, path"),
        ({"egm__toml": "comm_timeout_s = 1.0||comm_timeout_s = -1"}, "comm_timeout_s"),
        ({"egm__toml": "port = ||bogus = 1\nport = "}, "bogus"),
    ],
)
def test_a_configuration_the_driver_cannot_use_is_named(
    tmp_path: Path, edit: dict[str, str], message: str
) -> None:
    where = abb_files(tmp_path, **edit)
    with pytest.raises(DriverConfigError, match=message):
        load_egm_settings(where / "egm.toml")
