"""One agent process: its session from the shipped deploy config, the agent, until a signal.

``cell agent robot --connect tls/10.0.0.5:7447 --keys /etc/cell/keys`` runs `run_agent`.
The session opens from ``deploy/<kind>.json5`` (client mode, the agent's own lease) or
``--config``, with the endpoints overridden by ``--connect`` / ``--listen``, presenting the
certificate of the device's identity (``robot-r1``) from the cell's keys. SIGINT or SIGTERM
closes the agent and its session cleanly (everything undeclared), so the process never
hangs at exit.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

from cell.bus import Bus, BusOptions, deploy_config, open_session
from cell.celldesc import CellDescription
from cell.protocol import DEVICE_KINDS, DeviceId
from cell.protocol.access import identity
from devices.agent import Agent

__all__ = ["DRIVERS", "build_agent", "check_agent", "default_id", "run_agent"]

DRIVERS = ("sim",)
"""The drivers an agent can run; real protocol drivers join this list."""


def default_id(kind: str, cell: CellDescription) -> str:
    """The device id of ``kind`` in the cell description (modules have no default)."""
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
    if kind not in DEVICE_KINDS:
        raise ValueError(f"unknown agent kind {kind!r}: expected one of {', '.join(DEVICE_KINDS)}")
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


def run_agent(
    kind: str,
    *,
    cell: CellDescription,
    device_id: str | None = None,
    bus: BusOptions | None = None,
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
    options = bus or BusOptions()
    file = options.config if options.config is not None else deploy_config(kind)
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
    session = open_session(
        file, cell_id=cell.id, name=str(device), **options.session_args(identity(device))
    )
    with session:
        agent = build_agent(session, kind, device_id, cell, driver)
        try:
            agent.start()
            where = ", ".join(
                options.connect or options.listen or ["the endpoints of " + str(file)]
            )
            say(
                f"cell agent {device} ({driver}) of cell {cell.id!r} on {where} "
                f"({session.transport})"
            )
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
