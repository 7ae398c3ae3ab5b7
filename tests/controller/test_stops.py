"""How a run ends when something stops it between ticks, on the in-process simulated cell."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from cell.clients import DeviceStalled, EStopActive
from cell.controller.context import ControllerSettings
from cell.controller.executor import SetupError
from cell.controller.watchdog import Watchdog
from cell.operator import TerminalOperator
from cell.tasks import TaskHandler, TaskModel, TaskStatus, TaskType
from tests.controller.harness import TASKS, Cell

HEXAPOD = TASKS / "hexapod.xml"


def test_an_abort_after_clamping_turns_the_soft_servo_off(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    settings = ControllerSettings(soft_servo_docking=True)
    executor = cell.executor(cell.load(HEXAPOD), settings=settings)
    robot, plc = cell.clients.robot, cell.clients.plc
    soft: list[bool] = []
    soft_servo, clamp = robot.soft_servo, plc.clamp_chuck

    def record_soft_servo(active: bool, softness_percent: object = None) -> None:
        soft.append(active)
        soft_servo(active, softness_percent)  # type: ignore[arg-type]

    def clamp_then_abort() -> None:
        clamp()
        executor.watchdog.abort("aborted by the operator (Ctrl-C)")

    robot.soft_servo = record_soft_servo  # type: ignore[method-assign]
    plc.clamp_chuck = clamp_then_abort  # type: ignore[method-assign]
    executor.prepare()
    result = executor.run()
    dock = result.report.tasks[3]
    assert dock.status == "aborted"
    assert soft == [True, False]  # the dock's finally ran although it never resumed


class _Wait(TaskModel):
    NAMESPACE = "urn:test:cell-tasks:1"
    ELEMENT = "wait"


class _WaitHandler(TaskHandler[_Wait]):
    """A plug-in that ticks 50 times, unaware of devices; a fault at tick 5 must end it."""

    ticks = 0

    def update(self) -> TaskStatus:
        type(self).ticks += 1
        if type(self).ticks == 5:
            raise_on.device_fault(DeviceStalled("robot/r1", "stalled", "no state for 2 s"))
        return TaskStatus.COMPLETED if type(self).ticks >= 50 else TaskStatus.RUNNING


raise_on: Watchdog


def test_a_device_fault_stops_a_plug_in_task_as_failed(tmp_path: Path) -> None:
    global raise_on
    from cell import taskxml

    cell = Cell(tmp_path / "runs")
    registry = cell.registry()
    registry.register(TaskType(_Wait, _WaitHandler, origin="test"))
    path = tmp_path / "wait.xml"
    path.write_text(
        '<tasks xmlns="urn:cell:tasks:1" xmlns:t="urn:test:cell-tasks:1" version="1">'
        '<sequence><t:wait id="forever"/></sequence></tasks>'
    )
    executor = cell.executor(taskxml.load(path, registry=registry), registry=registry)
    raise_on = executor.watchdog
    executor.prepare()
    result = executor.run()
    task = result.report.tasks[0]
    assert (result.report.status, task.status) == ("failed", "failed")
    assert "robot/r1" in task.error
    assert "no state for 2 s" in task.error
    assert _WaitHandler.ticks == 5


def test_the_e_stop_outranks_the_stall_it_follows() -> None:
    stops: list[int] = []
    watchdog = Watchdog(lambda: stops.append(1))
    watchdog.device_fault(DeviceStalled("robot/r1", "stalled", "no state for 2 s"))
    assert not watchdog.aborted
    watchdog.device_fault(EStopActive("plc/p1", "estop", "e-stop active: light curtain"))
    assert watchdog.aborted
    assert "light curtain" in (watchdog.reason() or "")
    assert isinstance(watchdog.fault, EStopActive)
    assert stops == [1]  # stopped once, at the first


def test_a_prompt_ends_when_the_run_is_aborted_meanwhile() -> None:
    primary, secondary = os.openpty()
    with open(secondary, encoding="utf-8") as stdin, open(os.devnull, "w") as out:
        operator = TerminalOperator(stdin=stdin, out=out)
        aborted = threading.Event()
        operator.interrupted = aborted.is_set
        threading.Timer(0.3, aborted.set).start()
        answer = operator.acknowledge("Mount the reflector on hexapod-1.")
    os.close(primary)
    assert not answer.accepted
    assert "Ctrl-C" in answer.reason


def test_a_prompt_still_takes_the_operators_enter() -> None:
    primary, secondary = os.openpty()
    with open(secondary, encoding="utf-8") as stdin, open(os.devnull, "w") as out:
        os.write(primary, b"\n")
        answer = TerminalOperator(stdin=stdin, out=out).acknowledge("Mount it.", timeout_s=5.0)
    os.close(primary)
    assert answer.accepted
    assert answer.by == "operator"


def test_a_drill_after_the_tool_was_removed_is_refused(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    text = (TASKS / "drill.xml").read_text(encoding="utf-8")
    sequence = cell.load(TASKS / "drill.xml")
    assert 'action="mount-tool"' in text
    executor = cell.executor(sequence)
    executor.prepare()
    executor.context.plant.tool = "none"  # as an unmount-tool message leaves it
    drills = [h for h in executor.handlers if h.task.type_name() == "drill"]
    assert drills
    first = drills[0]
    first.tick()
    assert first.status is TaskStatus.FAILED
    assert "needs the drill in the chuck" in (first.error or "")


def test_a_new_simulated_cell_cannot_resume_a_run_left_docked(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    executor = cell.executor(cell.load(HEXAPOD))
    executor.prepare()
    executor.first = 5  # the adjust: probe, dock and unlock were done
    from cell.controller.executor import _plant_after

    executor.context.plant = _plant_after(executor.sequence, 5)
    with pytest.raises(SetupError, match=r"hexapod-1 docked.*--connect"):
        executor.rebuild_simulation()


def test_a_new_simulated_cell_gets_the_reflector_where_the_earlier_tasks_put_it(
    tmp_path: Path,
) -> None:
    cell = Cell(tmp_path / "runs")
    executor = cell.executor(cell.load(HEXAPOD))
    executor.prepare()
    executor.first = 2  # the probe was done: the reflector went onto hexapod-1
    done = executor.rebuild_simulation()
    assert done == ["message 'reflector-to-hexapod': mount-reflector hexapod-1"]
    assert executor.context.plant.reflector_on == "hexapod-1"
    assert cell.clients.world.reflector_on == "hexapod-1"
