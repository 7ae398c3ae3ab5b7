"""One agent process: its session from the shipped deploy config, the agent, until a signal.

``cell agent robot --connect tcp/10.0.0.5:7447`` runs `run_agent`. The session opens from
``deploy/<kind>.json5`` (client mode, the agent's own lease) or ``--config``, with the
endpoints overridden by ``--connect`` / ``--listen``. SIGINT or SIGTERM closes the agent
and its session cleanly (everything undeclared), so the process never hangs at exit.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from cell.bus import Bus, deploy_config, open_session
from cell.celldesc import CellDescription, CellDescriptionError, load_cell
from cell.protocol import DEVICE_KINDS, DeviceId
from devices.agent import Agent

__all__ = ["DRIVERS", "build_agent", "check_agent", "default_id", "load_cell_file", "run_agent"]

DRIVERS = ("sim",)
"""The drivers an agent can run; real protocol drivers join this list."""


def _check_kind(kind: str) -> None:
    if kind not in DEVICE_KINDS:
        raise ValueError(f"unknown agent kind {kind!r}: expected one of {', '.join(DEVICE_KINDS)}")


def default_id(kind: str, cell: CellDescription) -> str:
    """The device id of ``kind`` in the cell description (modules have no default)."""
    _check_kind(kind)
    if kind == "tracker":
        return cell.tracker.id
    if kind == "robot":
        return cell.robot.id
    if kind == "plc":
        return cell.plc.id
    ids = ", ".join(m.id for m in cell.modules) or "none"
    raise ValueError(f"a module agent needs --id: one of the cell's modules ({ids})")


def check_agent(kind: str, device_id: str, cell: CellDescription, driver: str) -> DeviceId:
    """The device an agent would serve; raises `ValueError` / `KeyError` saying what is wrong."""
    _check_kind(kind)
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}: available drivers: {', '.join(DRIVERS)}")
    if kind == "module":
        cell.module(device_id)  # raises KeyError naming the cell's modules
    elif device_id != default_id(kind, cell):
        raise ValueError(
            f"cell {cell.id!r} has no {kind} {device_id!r}; its {kind} is "
            f"{default_id(kind, cell)!r}"
        )
    return DeviceId(kind, device_id)


def build_agent(bus: Bus, kind: str, device_id: str, cell: CellDescription, driver: str) -> Agent:
    """The agent of ``kind`` with its ``driver`` (only ``sim`` so far)."""
    device = check_agent(kind, device_id, cell, driver)
    if kind == "tracker":
        from devices.tracker.agent import TrackerAgent
        from devices.tracker.sim_driver import SimTrackerDriver

        return TrackerAgent(bus, device, SimTrackerDriver(bus, device, cell))
    if kind == "robot":
        from devices.robot.agent import RobotAgent
        from devices.robot.sim_driver import SimRobotDriver

        return RobotAgent(bus, device, SimRobotDriver(bus, device, cell))
    if kind == "plc":
        from devices.plc.agent import PlcAgent
        from devices.plc.sim_driver import SimPlcDriver

        return PlcAgent(bus, device, SimPlcDriver(bus, device, cell))
    from devices.module.agent import ModuleAgent
    from devices.module.sim_driver import SimModuleDriver

    return ModuleAgent(bus, device, SimModuleDriver(bus, device, cell))


def load_cell_file(path: str | Path | None) -> CellDescription:
    """A cell description from TOML (``load_cell``) or the JSON a launcher writes."""
    if path is not None and Path(path).suffix == ".json":
        file = Path(path)
        try:
            return CellDescription.model_validate(json.loads(file.read_text(encoding="utf-8")))
        except (OSError, ValueError) as exc:
            raise CellDescriptionError(f"{file}: not a cell description: {exc}") from exc
    return load_cell(path)


def run_agent(
    kind: str,
    *,
    cell: CellDescription,
    device_id: str | None = None,
    config_file: str | Path | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    seed: int | None = None,
    driver: str = "sim",
    stop: threading.Event | None = None,
    say: Callable[[str], None] = print,
) -> int:
    """Run one agent until ``stop`` is set or SIGINT/SIGTERM arrives; the exit status.

    The status is 1 when the agent's driver failed (the agent then exits, so that its
    liveliness token vanishes and the controller sees the device lost), else 0.

    Raises `cell.bus.BusConfigError` when the session cannot open (no router reachable,
    a bad config), `ValueError` or `KeyError` for a kind, id or driver that does not exist.
    """
    from devices.sim.truth import with_seed

    cell = with_seed(cell, seed)
    device_id = device_id or default_id(kind, cell)
    device = check_agent(kind, device_id, cell, driver)
    file = config_file if config_file is not None else deploy_config(kind)
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
    bus = open_session(
        file,
        cell_id=cell.id,
        name=str(device),
        connect=list(connect) if connect else None,
        listen=list(listen) if listen else None,
    )
    with bus:
        agent = build_agent(bus, kind, device_id, cell, driver)
        try:
            agent.start()
            where = ", ".join(connect or listen or ["the endpoints of " + str(file)])
            say(f"cell agent {device} ({driver}) of cell {cell.id!r} on {where}")
            sys.stdout.flush()
            while not stop.wait(0.2) and not agent.failed.is_set():
                pass
        finally:
            agent.close()
    if agent.failed.is_set():
        say(f"cell agent {device} failed: {agent.failure}")
        return 1
    say(f"cell agent {device} stopped")
    return 0
