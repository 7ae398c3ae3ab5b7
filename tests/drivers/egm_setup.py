"""The shipped ABB files on a test's own loopback port, and a driver and controller on them."""

from __future__ import annotations

import shutil
from pathlib import Path

from cell.kinematics import irb4400
from devices.robot.egm import SHIPPED, EgmDriver, load_egm_settings
from tests.drivers.rsi_setup import free_udp_port
from tests.emulators.abb_egm import AbbEgmController, RapidGuards
from tests.emulators.plant import SimRobotPlant


def abb_files(
    tmp: Path,
    ip: str = "127.0.0.1",
    port: int | None = None,
    patient: bool = False,
    **edits: str,
) -> Path:
    """A copy of devices/robot/abb on ``ip``:``port``; ``patient``: a 3 s CommTimeout on both
    sides, for tests a loaded machine may stall for a moment."""
    where = tmp / "abb"
    shutil.copytree(SHIPPED, where)
    toml = where / "egm.toml"
    text = toml.read_text().replace('listen = "0.0.0.0"', f'listen = "{ip}"')
    toml.write_text(text.replace("port = 6510", f"port = {port or free_udp_port()}"))
    if patient:
        toml.write_text(toml.read_text().replace("comm_timeout_s = 1.0", "comm_timeout_s = 3.0"))
        module = where / "CellEgm.mod"
        module.write_text(module.read_text().replace("\\CommTimeout:=1", "\\CommTimeout:=3"))
    for name, change in edits.items():
        old, new = change.split("||")
        file = where / name.replace("__", ".")
        file.write_text(file.read_text().replace(old, new))
    return where


def egm_driver(where: Path) -> EgmDriver:
    return EgmDriver("robot/r1", irb4400(), load_egm_settings(where / "egm.toml"))


def controller_for(where: Path, driver: tuple[str, int], plant: SimRobotPlant | None = None):
    guards = RapidGuards.read(where / "CellEgm.mod")
    return AbbEgmController(guards, plant or SimRobotPlant(), driver)
