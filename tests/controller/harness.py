"""Runs task sequences through the real executor on the in-process simulated cell."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from cell import taskxml
from cell.celldesc import CellDescription, load_cell
from cell.controller.context import ControllerSettings
from cell.controller.events import Events
from cell.controller.executor import Executor, RunResult
from cell.controller.handlers import bind_core_handlers
from cell.controller.watchdog import Watchdog
from cell.learning.feedforward import Feedforward
from cell.operator import AutoOperator
from cell.protocol import Message
from cell.reachability import default_inverse_kinematics
from cell.store import Store
from cell.tasks import Environment, TaskRegistry
from cell.tasks.sequence import TaskSequence
from devices.inproc import SimCellClients, SimClock, SimTruth

ROOT = Path(__file__).resolve().parents[2]
TASKS = ROOT / "tasks"


def without_verify(path: Path) -> str:
    """A shipped task file without its closing verification (the message before it, and
    the verify): for tests of faults and stops on an uncalibrated cell."""
    text = path.read_text(encoding="utf-8")
    start = text.index("    <!-- the final state")
    return text[:start] + text[text.index("  </sequence>") :]


def calibrated_copy(template: Path, runs_dir: Path) -> Path:
    """``runs_dir`` holding a copy of the store of ``template``, where calibrate.xml ran."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(template / "cell.sqlite", runs_dir / "cell.sqlite")
    return runs_dir


MOVES = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="mm">
  <references>
    <location id="a"><position x="4000" y="-100" z="-250"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/></location>
    <location id="b"><position x="4040" y="-60" z="-210"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/></location>
  </references>
  <sequence>
    <message id="reflector"><text>Mount the reflector on c2.</text>
      <simulate action="mount-reflector" body="c2"/></message>
    <move id="to-a" to="a" point="c2" speed="200"/>
    <move id="to-b" to="b" point="c2" compensated="true"/>
    <move id="back" to="a" point="c2" compensated="true"/>
  </sequence>
</tasks>
"""
"""A reflector on c2, an uncompensated move and two compensated ones: the smallest run."""


def execute(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``cell execute ...`` as a user runs it, in a subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "cell", "execute", *args],
        cwd=cwd,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def only_report(runs: Path) -> Path:
    """The report of the one run in ``runs``."""
    (report,) = runs.glob("*/report.json")
    return report


def start_until(
    args: list[str],
    *,
    cwd: Path,
    env: Mapping[str, str],
    marker: str,
    stderr: int = subprocess.PIPE,
) -> subprocess.Popen[str]:
    """Start a command line and read its stdout up to the first line holding ``marker``."""
    process = subprocess.Popen(
        args,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=stderr,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    assert process.stdout is not None
    for line in process.stdout:
        if marker in line:
            break
    return process


@dataclass
class Recorder:
    """An event sink that keeps every event and calls hooks on them (fault injection)."""

    events: list[Message] = field(default_factory=list)
    hooks: list[Callable[[Message], None]] = field(default_factory=list)

    def publish(self, event: Message) -> None:
        self.events.append(event)
        for hook in list(self.hooks):
            hook(event)

    def of(self, kind: type[Message]) -> list[Message]:
        return [e for e in self.events if isinstance(e, kind)]


@dataclass
class Cell:
    """A simulated cell, its store and a recorder, shared by the runs of one test."""

    runs_dir: Path
    description: CellDescription = field(default_factory=load_cell)
    seed: int | None = None
    clients: SimCellClients = field(init=False)
    store: Store = field(init=False)
    recorder: Recorder = field(default_factory=Recorder)

    def __post_init__(self) -> None:
        self.clients = SimCellClients.for_cell(self.description, self.seed)
        self.store = Store.open(self.runs_dir)

    def load(self, source: Path | str, tmp: Path | None = None) -> TaskSequence:
        """A task file, or XML text written to ``tmp`` first."""
        path = Path(source) if tmp is None else tmp
        if tmp is not None:
            tmp.write_text(str(source), encoding="utf-8")
        environment = Environment.for_cell(
            self.description, self.store, default_inverse_kinematics(self.description)
        )
        return taskxml.load(path, environment=environment, registry=self.registry())

    def registry(self) -> TaskRegistry:
        return bind_core_handlers(TaskRegistry.default())

    def executor(
        self,
        sequence: TaskSequence,
        *,
        registry: TaskRegistry | None = None,
        settings: ControllerSettings | None = None,
        allow_nominal: bool = True,
        feedforward: Feedforward | None = None,
    ) -> Executor:
        """An executor on this cell; ``allow_nominal`` as ``cell execute --allow-nominal``
        (most tests run a few tasks on an uncalibrated cell; those of the calibrations and
        of the refusal say otherwise)."""
        clients = self.clients
        watchdog = Watchdog(clients.robot.stop)
        clients.faults.listeners.clear()
        clients.on_fault(watchdog.device_fault)
        return Executor(
            sequence=sequence,
            cell=self.description,
            store=self.store,
            clients=clients,  # type: ignore[arg-type]
            operator=AutoOperator(),
            registry=registry or self.registry(),
            events=Events(self.recorder),
            clock=SimClock(clients.world),
            watchdog=watchdog,
            truth=SimTruth(clients.world),  # type: ignore[arg-type]
            settings=settings,
            allow_nominal=allow_nominal,
            feedforward=feedforward,
        )

    def run(self, sequence: TaskSequence, resume: str | None = None, **kw: object) -> RunResult:
        executor = self.executor(sequence, **kw)  # type: ignore[arg-type]
        executor.prepare(resume)
        return executor.run()

    def close(self) -> None:
        self.store.close()
