"""Whether the cell can run at all, checked once before the first task.

A run that starts on a cell with its e-stop raised, its PLC's bus out of operation or its
robot faulted would finish whatever needs no motion and fail at the first motion, with a
journal of a run that could never have been done. So before anything happens (no run is
journaled, nothing moves, no recording starts) the controller asks the devices it has
just reached and refuses, with every reason at once and what to do about each. The devices
are present by then: reaching the cell waits for every device's liveliness token and state.
"""

from __future__ import annotations

from typing import Any

from cell.clients.errors import DeviceError, EStopActive

__all__ = ["NotReady", "readiness_problems"]


class NotReady(RuntimeError):  # noqa: N818 - a state of the cell, not a fault of the code
    """The cell cannot run; ``problems`` say why, one line each."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = problems


def readiness_problems(clients: Any) -> list[str]:
    """Every reason the cell of ``clients`` (`cell.clients.CellClients`) cannot run now."""
    problems: list[str] = []
    plc, robot = clients.plc, clients.robot
    try:
        image, estop = plc.image(), plc.estop()
    except EStopActive as exc:
        problems.append(_estop_problem(exc.reason))
    except DeviceError as exc:
        problems.append(str(exc))
    else:
        if image.estop or (estop is not None and estop.active):
            why = f"{estop.source}: {estop.reason}" if estop is not None and estop.reason else ""
            problems.append(_estop_problem(why))
        if not image.bus_ok:
            down = [f"{name} in {state}" for name, state in image.slaves.items() if state != "OP"]
            counter = f"working counter {image.working_counter} of {image.expected_working_counter}"
            problems.append(
                f"{plc.device}: its EtherCAT bus is not operational "
                f"({', '.join(down) or counter}), so it gives the robot no enable: check the "
                "cabling and the slaves"
            )
    try:
        fault = robot.state().fault
    except EStopActive:
        fault = None  # said above
    except DeviceError as exc:
        problems.append(str(exc))
    else:
        if fault:
            problems.append(f"{robot.device} is faulted: {fault}: reset it on its controller")
    return problems


def _estop_problem(why: str) -> str:
    return (
        f"the cell's e-stop is active{f' ({why})' if why else ''}: make the cell safe, then "
        "reset it at the PLC (`cell estop --reset` on the PLC's host)"
    )
