"""The shipped KUKA files on a test's own loopback port, and a driver and controller on them."""

from __future__ import annotations

import shutil
import socket
from pathlib import Path

from cell.kinematics import irb4400
from devices.robot.rsi import SHIPPED, RsiDriver, load_rsi_settings
from tests.emulators.kuka_rsi import ControllerConfig, KukaRsiController
from tests.emulators.plant import SimRobotPlant


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def kuka_files(
    tmp: Path,
    ip: str = "127.0.0.1",
    port: int | None = None,
    patient: bool = False,
    **edits: str,
) -> Path:
    """A copy of devices/robot/kuka with IP_NUMBER/PORT set; ``edits`` replace text in the
    files (file__name="old||new"). ``patient``: RSI tolerates 1000 late cycles in a row (4 s)
    and the driver 3 s of silence, for tests a loaded machine may stall for a moment."""
    where = tmp / "kuka"
    shutil.copytree(SHIPPED, where)
    ethernet = where / "cell_rsi_ethernet.xml"
    text = ethernet.read_text()
    text = text.replace("192.168.1.10", ip).replace("49152", str(port or free_udp_port()))
    ethernet.write_text(text)
    toml = where / "rsi.toml"
    toml.write_text(toml.read_text().replace('listen = "0.0.0.0"', f'listen = "{ip}"'))
    if patient:
        context = where / "cell_rsi.rsi.xml"
        text = context.read_text().replace(
            '"Timeout" ParamValue="100"', '"Timeout" ParamValue="1000"'
        )
        context.write_text(text)
        toml.write_text(toml.read_text().replace("[rsi]\n", "[rsi]\nsilence_ms = 3000\n", 1))
    for name, change in edits.items():
        old, new = change.split("||")
        file = where / name.replace("__", ".")
        file.write_text(file.read_text().replace(old, new))
    return where


def controller_for(where: Path, driver: tuple[str, int], plant: SimRobotPlant | None = None):
    config = ControllerConfig.read(
        where / "cell_rsi_ethernet.xml", where / "cell_rsi.rsi.xml", where / "cell_rsi.src"
    )
    return KukaRsiController(config, plant or SimRobotPlant(), driver)


def rsi_driver(where: Path) -> RsiDriver:
    return RsiDriver("robot/r1", irb4400(), load_rsi_settings(where / "rsi.toml"))
