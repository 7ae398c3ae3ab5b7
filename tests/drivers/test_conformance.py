"""Every registered driver, the simulated ones included, implements its kind's protocol.

Statically: mypy reads `devices.driver_types`, where each shipped driver stands as its
protocol. At run time: each driver of `devices.drivers.DriverRegistry` has every member
of its protocol with the protocol's parameters, opens, calls its agent back, and closes;
a robot driver reports valid poses, runs a short MoveL, refuses motion under the e-stop.
The RSI and EGM drivers run against their emulated controllers.
"""

from __future__ import annotations

import inspect
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cell.bus import Bus, deploy_config, free_endpoint, open_session
from cell.celldesc import load_cell
from cell.protocol import DeviceId
from devices.agent import DriverError
from devices.drivers import DriverContext, DriverRegistry, DriverType, protocol
from tests.drivers.egm_setup import abb_files
from tests.drivers.egm_setup import controller_for as egm_controller
from tests.drivers.rsi_setup import controller_for as rsi_controller
from tests.drivers.rsi_setup import kuka_files

ROOT = Path(__file__).resolve().parents[2]
REGISTRY = DriverRegistry.default()
DRIVERS = sorted(REGISTRY, key=lambda d: d.key)


def test_the_registry_has_every_shipped_driver() -> None:
    keys = {d.key for d in DRIVERS}
    assert {"robot.sim", "robot.rsi", "robot.egm", "tracker.sim", "plc.sim", "plc.ads",
            "module.sim"} <= keys  # fmt: skip
    assert not REGISTRY.broken


@pytest.fixture(scope="module")
def bus() -> Iterator[Bus]:
    endpoint = free_endpoint()
    with (
        open_session(name="router", mode="router", listen=[endpoint], multicast_scouting=False),
        open_session(
            deploy_config("robot"), cell_id="lab", name="conformance", connect=[endpoint]
        ) as bus,
    ):
        yield bus


def _members(proto: type) -> dict[str, Any]:
    """The protocol's own members (and its protocol bases'), name → attribute."""
    members: dict[str, Any] = {}
    for klass in reversed(proto.__mro__):
        if klass in (object,) or not getattr(klass, "_is_protocol", False):
            continue
        for name, value in vars(klass).items():
            if not name.startswith("_"):
                members[name] = value
        for name in getattr(klass, "__annotations__", {}):
            if not name.startswith("_"):
                members.setdefault(name, None)
    return members


def _check_members(driver: object, proto: type) -> None:
    for name, expected in _members(proto).items():
        assert hasattr(driver, name), f"{type(driver).__name__} lacks {proto.__name__}.{name}"
        if not inspect.isfunction(expected):
            continue
        actual = getattr(driver, name)
        want = list(inspect.signature(expected).parameters.values())[1:]  # without self
        have = list(inspect.signature(actual).parameters.values())
        assert [(p.name, p.kind) for p in have] == [(p.name, p.kind) for p in want], (
            f"{type(driver).__name__}.{name}{inspect.signature(actual)} is not "
            f"{proto.__name__}.{name}{inspect.signature(expected)}"
        )
        for p, q in zip(have, want, strict=True):
            if q.default is not inspect.Parameter.empty:
                assert p.default is not inspect.Parameter.empty, f"{name}({p.name}) needs a default"


class _Rig:
    """A driver built through its DriverType, with whatever robot side it needs."""

    def __init__(self, driver_type: DriverType, bus: Bus, tmp: Path) -> None:
        cell = load_cell()
        kind = driver_type.kind
        device_id = {"tracker": cell.tracker.id, "robot": cell.robot.id, "plc": cell.plc.id}
        device = DeviceId(kind, device_id.get(kind, cell.modules[0].id))
        config = None
        self.robot_side: Any = None
        if driver_type.name == "rsi":
            self.files = kuka_files(tmp, patient=True)
            config = self.files / "rsi.toml"
        elif driver_type.name == "egm":
            self.files = abb_files(tmp, patient=True)
            config = self.files / "egm.toml"
        elif driver_type.key == "plc.ads":
            from tests.drivers.ads_setup import PlcProgram

            self.robot_side = PlcProgram([m.id for m in cell.modules]).start()
            config = self.robot_side.write_config(tmp)
        self.driver = driver_type.build(DriverContext(bus, device, cell, config))
        self.name = driver_type.name

    def open(self, callback: Any, events: Any) -> None:
        self.driver.open(callback, events)
        if self.name == "rsi":
            self.robot_side = rsi_controller(self.files, self.driver.address)
        elif self.name == "egm":
            self.robot_side = egm_controller(self.files, self.driver.address)
        if self.robot_side is not None and self.name != "ads":
            self.robot_side.start()

    def close(self) -> None:
        self.driver.close()
        if self.robot_side is not None:
            self.robot_side.stop()


@pytest.mark.parametrize("driver_type", DRIVERS, ids=[d.key for d in DRIVERS])
def test_a_driver_implements_its_protocol_and_lives_through_open_and_close(
    driver_type: DriverType, bus: Bus, tmp_path: Path
) -> None:
    rig = _Rig(driver_type, bus, tmp_path)
    _check_members(rig.driver, protocol(driver_type.kind))
    calls: list[Any] = []
    events: list[tuple[str, str]] = []
    rig.open(calls.append, lambda level, text: events.append((level, text)))
    try:
        if driver_type.kind in ("robot", "tracker"):  # a stream: the agent is called back
            deadline = time.monotonic() + 10.0
            while not calls and time.monotonic() < deadline:
                time.sleep(0.02)
            assert calls, f"{driver_type.key} never called its agent back"
        if driver_type.kind == "robot":
            _robot_behaviour(rig.driver, calls)
        elif driver_type.kind == "plc":
            assert rig.driver.image() is not None  # called back only on a change
        elif driver_type.kind == "module":
            assert rig.driver.status() is not None
        assert not [e for e in events if e[0] == "fault"], events
    finally:
        closing = threading.Thread(target=rig.close, daemon=True)
        closing.start()
        closing.join(10.0)
        assert not closing.is_alive(), f"{driver_type.key} did not close"


def _robot_behaviour(driver: Any, reports: list[Any]) -> None:
    report = reports[-1]
    assert report.T_base_flange.shape == (4, 4)
    assert np.all(np.isfinite(report.T_base_flange))
    assert len(report.joints_rad) == 6
    target = report.T_base_flange.copy()
    target[2, 3] += 0.005
    done = driver.move(
        "MoveL", target, speed_mps=0.05, speed_rad_s=None, zone_m=None,
        configuration=None, deadline=time.monotonic() + 30.0,
    )  # fmt: skip
    assert np.linalg.norm(done.T_base_flange[:3, 3] - target[:3, 3]) < 1e-3
    driver.stop()  # at rest: nothing happens
    driver.estop(True)
    with pytest.raises(DriverError) as refused:
        driver.move(
            "MoveL", report.T_base_flange, speed_mps=0.05, speed_rad_s=None, zone_m=None,
            configuration=None, deadline=time.monotonic() + 5.0,
        )  # fmt: skip
    assert refused.value.code == "estop"
    driver.estop(False)


def test_realtime_drivers_have_the_cycle_interface() -> None:
    from devices.robot.driver import RealtimeRobotDriver
    from devices.robot.egm import EgmDriver
    from devices.robot.rsi import RsiDriver

    for klass in (RsiDriver, EgmDriver):
        for name in _members(RealtimeRobotDriver):
            assert hasattr(klass, name), f"{klass.__name__} lacks {name}"


@pytest.mark.slow
def test_a_type_checker_holds_every_driver_to_its_protocol(tmp_path: Path) -> None:
    mypy = shutil.which("mypy", path=str(Path(sys.executable).parent)) or shutil.which("mypy")
    if mypy is None:
        pytest.skip("mypy is not installed (pip install -e '.[test]')")
    result = subprocess.run(
        [
            mypy, "--follow-imports=silent", "--ignore-missing-imports", "--no-error-summary",
            "--cache-dir", str(ROOT / ".mypy_cache"), "devices/driver_types.py",
            "devices/drivers.py", "devices/robot/rsi.py", "devices/robot/egm.py",
            "devices/robot/streaming.py", "devices/robot/setpoints.py",
        ],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_type_check_catches_a_driver_that_breaks_its_protocol(tmp_path: Path) -> None:
    """The check can fail: a driver whose move lacks a parameter is flagged."""
    mypy = shutil.which("mypy", path=str(Path(sys.executable).parent)) or shutil.which("mypy")
    if mypy is None:
        pytest.skip("mypy is not installed (pip install -e '.[test]')")
    broken = tmp_path / "broken_driver.py"
    broken.write_text(
        "from devices.robot.driver import RobotDriver\n"
        "from devices.robot.rsi import RsiDriver\n"
        "class Broken(RsiDriver):\n"
        "    def stop(self, hard: bool) -> None: ...\n"
        "def check(b: Broken) -> RobotDriver:\n"
        "    return b\n"
    )
    result = subprocess.run(
        [mypy, "--follow-imports=silent", "--ignore-missing-imports", str(broken)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={"MYPYPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert result.returncode != 0
    assert "stop" in result.stdout
