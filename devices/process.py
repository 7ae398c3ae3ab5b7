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
from pathlib import Path

from cell.bus import Bus, BusOptions, deploy_config, open_session
from cell.celldesc import CellDescription
from cell.protocol import DEVICE_KINDS, DeviceId
from cell.protocol.access import identity
from devices.agent import Agent
from devices.drivers import DriverContext, DriverRegistry, DriverType

__all__ = ["build_agent", "check_agent", "default_id", "run_agent"]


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
    driver_type(kind, driver)  # raises naming the installed drivers
    if kind == "module":
        cell.module(device_id)  # raises KeyError naming the cell's modules
    elif device_id != default_id(kind, cell):
        raise ValueError(
            f"cell {cell.id!r} has no {kind} {device_id!r}; its {kind} is "
            f"{default_id(kind, cell)!r}"
        )
    return DeviceId(kind, device_id)


def driver_type(kind: str, driver: str) -> DriverType:
    """The registered ``driver`` of ``kind`` (`devices.drivers`); a `ValueError` lists them."""
    return DriverRegistry.default().get(kind, driver)


def build_agent(
    bus: Bus,
    kind: str,
    device_id: str,
    cell: CellDescription,
    driver: str,
    driver_config: str | Path | None = None,
    panel: Path | None = None,
) -> Agent:
    """The agent of ``kind`` with its ``driver``, built from ``driver_config`` if it needs one;
    a PLC agent serves its local reset panel at ``panel`` (none: only `PlcAgent.panel_reset`,
    in-process)."""
    device = check_agent(kind, device_id, cell, driver)
    config = Path(driver_config) if driver_config is not None else None
    instance = driver_type(kind, driver).build(DriverContext(bus, device, cell, config))
    if kind == "tracker":
        from devices.tracker.agent import TrackerAgent

        return TrackerAgent(bus, device, instance)
    if kind == "robot":
        from devices.robot.agent import RobotAgent

        return RobotAgent(bus, device, instance)
    if kind == "plc":
        from devices.plc.agent import PlcAgent

        return PlcAgent(bus, device, instance, panel=panel)
    from devices.module.agent import ModuleAgent

    return ModuleAgent(bus, device, instance)


def run_agent(
    kind: str,
    *,
    cell: CellDescription,
    device_id: str | None = None,
    bus: BusOptions | None = None,
    seed: int | None = None,
    driver: str = "sim",
    driver_config: str | Path | None = None,
    panel: Path | None = None,
    stop: threading.Event | None = None,
    say: Callable[[str], None] = print,
) -> int:
    """Run one agent until ``stop`` is set or SIGINT/SIGTERM arrives; the exit status.

    The status is 1 when the agent failed (a driver or one of its threads: the agent then
    exits, so that its liveliness token vanishes and the controller sees the device lost),
    else 0. A PLC agent serves its local reset panel at ``panel``, by default
    `cell.safety.panel.default_panel_path`.

    Raises `cell.bus.BusConfigError` when the session cannot open (no router reachable,
    a bad config), `ValueError` or `KeyError` for a kind, id or driver that does not exist
    (or a driver config it cannot use), `AgentError` when the device is on the bus already,
    `PanelError` when the PLC's panel cannot be opened.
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
    if kind == "plc" and panel is None:
        from cell.safety.panel import default_panel_path

        panel = default_panel_path(cell.id, device_id)
    with session:
        agent = build_agent(session, kind, device_id, cell, driver, driver_config, panel)
        try:
            agent.start()
            where = ", ".join(
                options.connect or options.listen or ["the endpoints of " + str(file)]
            )
            say(
                f"cell agent {device} ({driver}) of cell {cell.id!r} on {where} "
                f"({session.transport})"
            )
            if panel is not None and kind == "plc":
                say(f"cell agent {device}: e-stop latched at start; reset it at the panel {panel}")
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
