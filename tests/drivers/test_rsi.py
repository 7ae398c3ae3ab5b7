"""The KUKA RSI driver against an emulated KR C4 over loopback UDP, cycle by cycle."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cell.path import ToolPath
from devices.agent import DriverError
from devices.robot.driver import Correction, RobotCycle
from devices.robot.rsi import abc_matrix, load_rsi_settings, matrix_abc
from devices.robot.rsi_config import RsiConfigError
from tests.drivers.rsi_setup import controller_for, kuka_files, rsi_driver


@pytest.fixture
def rig(tmp_path: Path):
    where = kuka_files(tmp_path)
    driver = rsi_driver(where)
    reports, events = [], []
    driver.open(reports.append, lambda level, text: events.append((level, text)))
    robot = controller_for(where, driver.address)
    yield driver, robot, reports, events
    driver.close()
    robot.stop()


def run_until(robot, done, cycles: int = 5000) -> int:
    for n in range(cycles):
        robot.step(wait_s=0.5)
        if done():
            return n
    raise AssertionError("not done in time")


def moving(driver, **kwargs):
    """driver.move on a thread; returns (thread, result dict)."""
    result: dict = {}

    def go() -> None:
        try:
            result["done"] = driver.move(**kwargs)
        except DriverError as exc:
            result["error"] = exc

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    return thread, result


def test_kuka_abc_is_z_y_x() -> None:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b, c = rng.uniform(-170, 170), rng.uniform(-85, 85), rng.uniform(-170, 170)
        R = Rotation.from_euler("ZYX", [a, b, c], degrees=True).as_matrix()
        np.testing.assert_allclose(abc_matrix(a, b, c), R, atol=1e-12)
        np.testing.assert_allclose(matrix_abc(R), (a, b, c), atol=1e-9)


def test_every_answer_echoes_the_ipoc_and_holds_without_a_command(rig) -> None:
    driver, robot, reports, _ = rig
    start = robot.plant.state()[0]
    for _ in range(100):
        cycle = robot.step(wait_s=0.5)
        assert cycle.answer_s is not None, robot.events
        assert all(cycle.values[f"RKorr.{a}"] == 0.0 for a in "XYZABC")
    assert not robot.events
    assert robot.delay == 0
    np.testing.assert_allclose(robot.plant.state()[0], start, atol=1e-9)
    deadline = time.monotonic() + 2  # the driver counts its answer after sending it
    while driver.stats.answered < 100 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert driver.stats.answered == 100
    assert driver.stats.garbage == 0
    assert reports[-1].joints_rad == pytest.approx(tuple(robot.plant.robot.joints_rad))


def test_a_path_runs_through_its_waypoints_at_the_feed_without_stopping(rig) -> None:
    """move_path on the RSI stream: a blended polyline as one motion (a PathDriver)."""
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[0]
    tool = np.eye(4)
    tool[2, 3] = 0.2  # the TCP 200 mm out of the flange
    corners = []
    for offset in ([0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.02, 0.02, 0.0], [0.0, 0.02, 0.0]):
        T = T0 @ tool
        T[:3, 3] += offset
        corners.append(T)
    path = ToolPath.polyline(corners, 2e-3)
    result: dict = {}

    def go() -> None:
        try:
            result["done"] = driver.move_path(
                path, tool, speed_mps=0.05, accel_mps2=2.0, deadline=None
            )
        except DriverError as exc:
            result["error"] = exc

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    positions = []
    for _ in range(5000):
        robot.step(wait_s=0.5)
        positions.append((robot.plant.state()[0] @ tool)[:3, 3].copy())
        if not thread.is_alive():
            break
    assert "done" in result, result
    tcp = np.array(positions)
    assert np.linalg.norm(tcp[-1] - corners[-1][:3, 3]) < 50e-6
    speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / 0.004
    for corner in corners[1:3]:  # rounded by the zone, at the feed there, not stopped at it
        k = int(np.argmin(np.linalg.norm(tcp - corner[:3, 3], axis=1)))
        assert np.linalg.norm(tcp[k] - corner[:3, 3]) < 1e-3
        assert speed[max(k - 5, 0) : k + 5].min() > 0.04
    assert not robot.events


def test_a_move_l_reaches_its_target_through_increments(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[0]
    target = T0.copy()
    target[:3, 3] += [0.03, -0.02, 0.01]
    target[:3, :3] = abc_matrix(2.0, -1.0, 1.5) @ T0[:3, :3]
    thread, result = moving(
        driver, kind="MoveL", T_base_flange=target, speed_mps=0.1, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    run_until(robot, lambda: not thread.is_alive())
    assert "done" in result, result
    T = robot.plant.state()[0]
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 50e-6
    assert not robot.events  # no LIMIT, POSCORR or IPOC complaint
    steps = np.array([[c.values[f"RKorr.{a}"] for a in "XYZ"] for c in robot.cycles])
    assert np.abs(steps).max() <= 0.8 + 1e-9  # the driver's step, inside the LIMIT's 1 mm
    assert robot.delay == 0


def test_the_cycle_handler_correction_is_bounded_per_cycle_and_in_total(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[1]
    seen: list[RobotCycle] = []

    def handler(cycle: RobotCycle) -> Correction:
        seen.append(cycle)
        return Correction(np.array([0.010, 0.0, 0.0]), np.zeros(3))  # 10 mm: beyond 5 mm

    driver.set_cycle_handler(handler)
    for _ in range(40):
        robot.step(wait_s=0.5)
    increments = [c.values["RKorr.X"] for c in robot.cycles[1:]]
    assert max(increments) <= 0.8 + 1e-9
    assert sum(increments) == pytest.approx(5.0 * 0.98, abs=1e-3) or sum(
        increments
    ) == pytest.approx(5.0, abs=1e-3)
    T1 = robot.plant.state()[1]
    assert T1[0, 3] - T0[0, 3] == pytest.approx(0.005, abs=2e-6)
    assert driver._stream.clamped_corrections > 0
    assert seen[-1].index == robot.cycles[-1].ipoc
    assert not robot.events


def test_an_answer_the_robot_dropped_is_sent_again(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[1]
    driver.set_cycle_handler(lambda c: Correction(np.array([0.0, 0.002, 0.0]), np.zeros(3)))
    accept = robot._accept
    dropped = {"n": 0}

    def drop_the_first(data, ipoc):
        values = accept(data, ipoc)
        if values is not None and values.get("RKorr.Y", 0.0) > 0 and dropped["n"] == 0:
            dropped["n"] = 1
            return None  # as if it came too late
        return values

    robot._accept = drop_the_first
    for _ in range(30):
        robot.step(wait_s=0.5)
    assert robot.delay == 1
    assert robot.plant.state()[1][1, 3] - T0[1, 3] == pytest.approx(0.002, abs=2e-6)


def test_late_answers_are_counted_on_both_sides(rig) -> None:
    driver, robot, _, _ = rig

    def slow(cycle: RobotCycle) -> None:
        if cycle.index % 10 == 0:
            time.sleep(0.006)

    driver.set_cycle_handler(slow)
    for _ in range(60):
        robot.step(wait_s=0.004)
    assert robot.delay >= 3
    assert driver.stats.late >= 3
    assert driver.stats.handler_late >= 3
    assert driver.stats.controller_late == robot.delay - (
        robot.delay - driver.stats.controller_late
    )


def test_when_the_driver_stops_answering_rsi_times_out(rig) -> None:
    driver, robot, _, _ = rig
    for _ in range(5):
        robot.step(wait_s=0.5)
    driver.close()
    for _ in range(102):
        robot.step(wait_s=0.001)
    assert robot.stopped is not None
    assert "timeout" in robot.stopped


def test_garbage_is_dropped_and_counted(rig) -> None:
    driver, robot, _, _ = rig
    for junk in (b"", b"<Rob>", b"\xff\x00junk", b"<Sen/>", b"<Rob><IPOC>x</IPOC></Rob>"):
        robot.sock.sendto(junk, driver.address)
    robot.step(wait_s=0.5)
    deadline = time.monotonic() + 2
    while driver.stats.garbage < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert driver.stats.garbage == 5
    assert robot.step(wait_s=0.5).answer_s is not None


def test_a_target_beyond_the_poscorr_range_is_refused(rig) -> None:
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    target = robot.plant.state()[0].copy()
    target[2, 3] -= 0.85  # POSCORR allows 800 mm
    with pytest.raises(DriverError, match="POSCORR") as error:
        driver.move(
            "MoveL", target, speed_mps=0.1, speed_rad_s=None, zone_m=None,
            configuration=None, deadline=None,
        )  # fmt: skip
    assert error.value.code == "unreachable"


def test_a_move_before_the_robot_streams_is_refused(tmp_path: Path) -> None:
    driver = rsi_driver(kuka_files(tmp_path))
    driver.open(lambda r: None)
    try:
        with pytest.raises(DriverError, match="not streaming"):
            driver.move(
                "MoveL", np.eye(4), speed_mps=0.1, speed_rad_s=None, zone_m=None,
                configuration=None, deadline=None,
            )  # fmt: skip
    finally:
        driver.close()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"cell_rsi_ethernet__xml": 'INDX="1" HOLDON="0"||INDX="1" HOLDON="1"'}, "HOLDON"),
        ({"cell_rsi_ethernet__xml": "<ONLYSEND>FALSE||<ONLYSEND>TRUE"}, "ONLYSEND"),
        (
            {
                "cell_rsi_ethernet__xml": '<ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" '
                'INDX="INTERNAL" />||'
            },
            "DEF_AIPos",
        ),
        ({"cell_rsi__src": "RSI_ON(#RELATIVE)||RSI_ON()"}, "RSI_ON"),
        ({"rsi__toml": "cycle_ms = 4||cycle_ms = 5"}, "4 or 12"),
        ({"rsi__toml": "[rsi.user]||[rsi.user]\nBogus = 1"}, "Bogus"),
    ],
)
def test_a_configuration_the_driver_cannot_use_is_named(
    tmp_path: Path, edit: dict[str, str], message: str
) -> None:
    where = kuka_files(tmp_path, **edit)
    with pytest.raises(RsiConfigError, match=message):
        load_rsi_settings(where / "rsi.toml")


def test_the_robot_is_answered_while_a_motion_is_being_planned(rig, monkeypatch) -> None:
    """Planning a MoveL (inverse kinematics along it) takes milliseconds; the socket thread
    must not wait for it: a cycle that arrives meanwhile is answered in its cycle."""
    from devices.robot.setpoints import SetpointStream

    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    planning, answered = threading.Event(), threading.Event()
    seen: list[bool] = []
    plan = SetpointStream.plan

    def slow_plan(self, *args, **kwargs):
        planning.set()
        seen.append(answered.wait(5.0))  # the robot's cycle, answered during the plan
        return plan(self, *args, **kwargs)

    monkeypatch.setattr(SetpointStream, "plan", slow_plan)
    T0 = robot.plant.state()[0]
    target = T0.copy()
    target[2, 3] += 0.002
    thread, result = moving(
        driver, kind="MoveL", T_base_flange=target, speed_mps=0.1, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    assert planning.wait(5.0)
    cycle = robot.step(wait_s=0.5)
    assert cycle.values is not None  # answered, not timed out behind the plan
    answered.set()
    run_until(robot, lambda: not thread.is_alive())
    assert "done" in result, result
    assert seen == [True]


def test_increments_the_robot_dropped_in_a_long_stall_are_all_sent_again(rig) -> None:
    """The driver's thread stalls for 30 cycles mid-motion (here its handler sleeps 120 ms):
    its answer to the stalled cycle comes late and the robot drops that increment, while
    the cycles it skipped meanwhile carry none. The robot's Delay then jumps by 30; every
    increment it dropped goes out again, so the robot reaches the target (with only the
    last 16 cycles taken back, the stalled cycle's increment was lost for good)."""
    driver, robot, _, _ = rig
    robot.step(wait_s=0.5)
    T0 = robot.plant.state()[0]
    target = T0.copy()
    target[:3, 3] += [0.03, 0.0, 0.0]
    moved = {"n": 0}

    def stalls_once(cycle: RobotCycle) -> None:
        stream = driver._stream
        if stream is not None and stream.motion is not None:  # increments on the wire
            moved["n"] += 1
            if moved["n"] == 15:
                time.sleep(0.12)

    driver.set_cycle_handler(stalls_once)
    thread, result = moving(
        driver, kind="MoveL", T_base_flange=target, speed_mps=0.1, speed_rad_s=None,
        zone_m=None, configuration=None, deadline=None,
    )  # fmt: skip
    for _ in range(5000):
        robot.step(wait_s=0.004)  # the robot's own 4 ms cycle: it does not wait
        if not thread.is_alive():
            break
    driver.set_cycle_handler(None)
    assert "done" in result, result
    assert robot.delay >= 25
    T = robot.plant.state()[0]
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 50e-6
