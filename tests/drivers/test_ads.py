"""The ADS driver against pyads's test server on loopback, with a PLC program behind it."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("pyads")

from devices.agent import DriverError
from devices.plc.ads import AdsConfig, AdsPlcDriver
from tests.drivers.ads_setup import PlcProgram

MODULES = ["hexapod-1"]


@pytest.fixture
def plc() -> Iterator[PlcProgram]:
    program = PlcProgram(MODULES).start()
    yield program
    program.stop()


@pytest.fixture
def driver(plc: PlcProgram) -> Iterator[tuple[AdsPlcDriver, threading.Event]]:
    changed = threading.Event()
    ads = AdsPlcDriver(plc.config)
    ads.open(changed.set)
    yield ads, changed
    ads.close()


def _wait(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_the_driver_reads_the_process_image(driver, plc: PlcProgram) -> None:
    ads, _ = driver
    assert _wait(lambda: ads.image().cycle > 0)
    image = ads.image()
    assert image.slaves == {"io": "OP", "tracker": "OP", "robot": "OP"}
    assert image.working_counter == image.expected_working_counter == 9
    assert set(image.inputs) == {
        "chuck_clamped", "pre_pressure", "depth_reached", "abort", "estop_ok",
        "docked.hexapod-1", "locked.hexapod-1",
    }  # fmt: skip
    assert image.inputs["estop_ok"]
    assert not image.inputs["chuck_clamped"]
    assert set(image.outputs) == {"chuck_release", "spindle_on", "drill_feed", "unlock.hexapod-1"}
    assert not any(image.outputs.values())
    assert not image.estop


def test_a_change_on_the_plc_arrives_as_a_notification(driver, plc: PlcProgram) -> None:
    ads, changed = driver
    changed.clear()
    before = ads.notifications_received
    plc.set_input("docked.hexapod-1", True)
    assert changed.wait(2.0)
    assert ads.notifications_received > before
    assert ads.image().inputs["docked.hexapod-1"]
    plc.set("nSlave_tracker", 4)
    assert _wait(lambda: ads.image().slaves["tracker"] == "SAFEOP")


def test_outputs_are_written_and_applied_by_the_program(driver, plc: PlcProgram) -> None:
    ads, _ = driver
    cycle = ads.set_outputs({"spindle_on": True, "unlock.hexapod-1": True})
    image = ads.image()
    assert image.outputs["spindle_on"]
    assert image.outputs["unlock.hexapod-1"]
    assert image.cycle >= cycle > 0
    ads.set_outputs({"unlock.hexapod-1": False})
    assert not ads.image().outputs["unlock.hexapod-1"]


def test_an_interlock_refusal_names_the_programs_reason(driver, plc: PlcProgram) -> None:
    ads, _ = driver
    with pytest.raises(DriverError, match="drill_feed: refused by the PLC: drill feed needs") as e:
        ads.set_outputs({"drill_feed": True})
    assert e.value.code == "interlock"
    assert not plc.get("bReq_drill_feed")  # the refused request does not linger
    plc.set_input("pre_pressure", True)
    ads.set_outputs({"spindle_on": True})
    ads.set_outputs({"drill_feed": True})
    assert ads.image().outputs["drill_feed"]


def test_the_e_stop_latches_drops_the_outputs_and_refuses_new_ones(driver, plc) -> None:
    ads, _ = driver
    ads.set_outputs({"spindle_on": True})
    ads.estop(True, "operator")
    image = ads.image()
    assert image.estop
    assert image.estop_reason == "requested"
    assert not any(image.outputs.values())
    with pytest.raises(DriverError, match="e-stop") as e:
        ads.set_outputs({"spindle_on": True})
    assert e.value.code == "estop"
    plc.set_input("estop_ok", False)  # the safety chain opens: releasing cannot clear it
    with pytest.raises(DriverError, match="stays active: safety chain open"):
        ads.estop(False, "operator")
    plc.set_input("estop_ok", True)
    ads.estop(False, "operator")
    assert not ads.image().estop
    assert not ads.image().outputs["spindle_on"]  # releasing energises nothing


def test_an_unknown_output_is_a_bad_request(driver) -> None:
    ads, _ = driver
    with pytest.raises(DriverError, match="no output 'laser'") as e:
        ads.set_outputs({"laser": True})
    assert e.value.code == "bad_request"


# pyads's test server answers an unknown symbol with a KeyError in its own thread.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_program_without_a_symbol_is_refused_by_name(plc: PlcProgram) -> None:
    config = AdsConfig.for_modules(
        plc.config.ams_net_id, plc.ip_address, [*MODULES, "pogo-2"], timeout_ms=300
    )
    with pytest.raises(DriverError, match=r"no symbol 'GVL_Cell\.bIn_docked_pogo_2'"):
        AdsPlcDriver(config).open(lambda: None)


def test_the_config_file_is_checked(tmp_path: Path, plc: PlcProgram) -> None:
    path = plc.write_config(tmp_path)
    config = AdsConfig.load(path, MODULES)
    assert config.ams_net_id == plc.config.ams_net_id
    assert config.port == 851
    bad = tmp_path / "bad.toml"
    bad.write_text('[ads]\nams_net_id = "1.2.3.4.1.1"\nip = "10.0.0.1"\n')
    with pytest.raises(DriverError, match=r"bad.toml: needs an \[ads\] table"):
        AdsConfig.load(bad, MODULES)
    bad.write_text('[ads]\nams_net_id = "1.2.3.4.1.1"\nip_address = "1.2.3.4"\ncycle = 1\n')
    with pytest.raises(DriverError, match=r"does not know: \['cycle'\]"):
        AdsConfig.load(bad, MODULES)
