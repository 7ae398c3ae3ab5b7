"""What each fault costs: how soon it is noticed and how far the robot goes after it.

``cell bench faults`` runs one simulated cell as processes (`cell.launcher.SimCell`) and,
for each fault of issue 15, moves the robot 0.3 m at 0.1 m/s, injects the fault 0.5 s into
the move, and measures from the simulation's truth (the flange's true pose, which the
robot agent publishes at every tick it moves, stamped with CLOCK_MONOTONIC, one clock for
every process of the host):

- **reported**: when the controller side (this bench's `cell.clients.CellClients`, or the
  robot agent's own event when the controller is the fault) named the fault;
- **still**: from when on the robot's flange moved slower than 5 mm/s (5 % of its speed;
  the servo's settling below that is not travel);
- **travel**: how far the flange went after the fault.

The faults: each agent killed (SIGKILL) and frozen (SIGSTOP), the router killed, the
controller (`cell.bench.mover`, a process of its own) killed and frozen, and the
controller cut off by a network partition (`cell.bench.partition`, in network namespaces;
root only). A killed or frozen robot agent takes the simulated robot with it, so its
travel is that of a frozen model (none); what matters there is that the controller raises
the e-stop through the PLC, which the table times instead.

Then a flood of every kind of message: each stream of `cell.protocol.streams` (copies of a
real sample, put as fast as one process can) and each command of `COMMANDS` and
`SIM_COMMANDS` (queries with a valid request), from a process of its own
(`cell.bench.flood`), for ``flood_s`` seconds each (2 s by default, 60 s with ``--full``).
For each: messages sent, the largest peak memory growth of any agent (VmHWM after the
flood minus VmRSS before, `/proc`), what the controller side reported, and whether the
cell still works afterwards (the tracker measures, the robot moves).

Goals (issue 15): the robot stands still within 250 ms of any fault, a partition
included; no agent grows by 20 MB under a 60 s flood.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import zenoh
from pydantic import BaseModel
from rich.console import Console
from rich.table import Table

from cell import protocol as p
from cell.bus import Bus, Queue, QueueOverflowError, deploy_config, open_session
from cell.clients import CellClients, DeviceError
from cell.geometry import Pose
from cell.launcher import SimCell, router_command, spawn
from cell.protocol.examples import example_request

__all__ = ["FaultRow", "FloodRow", "main"]

M = TypeVar("M", bound=p.Message)

SPEED_MPS = 0.1
DISTANCE_M = 0.3
INTO_MOVE_S = 0.5
SETTLE_S = 3.0
WATCH_S = 2.0
STILL_MPS = 0.005  # slower than this from then on, the flange stands still (5 % of 0.1 m/s)


@dataclass
class FaultRow:
    fault: str
    reported_s: float | None = None
    still_s: float | None = None
    travel_m: float | None = None
    note: str = ""


@dataclass
class FloodRow:
    kind: str
    key: str
    seconds: float
    sent: int | None = None
    growth_mb: float | None = None
    grown: str = ""
    reaction: str = ""
    works: str = ""


class Track:
    """A position stream as (device time, position): the flange's true pose in world, or
    the robot's report in base."""

    def __init__(self, bus: Bus, key: str, model: type[p.StreamMessage]) -> None:
        self._queue = bus.queue(key, model, capacity=200_000)
        self._t: list[float] = []
        self._p: list[tuple[float, float, float]] = []

    def _drain(self) -> None:
        for message in _drain(self._queue):
            pose = getattr(message, "T_world_body", None) or message.T_base_flange  # type: ignore[attr-defined]
            if not self._t or message.t_s > self._t[-1]:
                self._t.append(message.t_s)
                self._p.append(pose.position_m)

    def at(self, t: float) -> tuple[float, float, float] | None:
        self._drain()
        before = [i for i, ti in enumerate(self._t) if ti <= t]
        return self._p[before[-1]] if before else None

    def after(self, t_fault: float) -> tuple[float | None, float | None]:
        """(seconds from the fault until it stood still, travel after the fault)."""
        self._drain()
        before = [i for i, t in enumerate(self._t) if t <= t_fault]
        if not before:
            return None, None
        start = before[-1]
        last_moving = start
        for i in range(start + 1, len(self._t)):
            dt = max(self._t[i] - self._t[i - 1], 1e-6)
            if math.dist(self._p[i], self._p[i - 1]) / dt > STILL_MPS:
                last_moving = i
        travel = math.dist(self._p[-1], self._p[start])
        return max(self._t[last_moving] - t_fault, 0.0), travel

    def clear(self) -> None:
        self._drain()
        self._t.clear()
        self._p.clear()


class Bench:
    """One simulated cell, this bench's controller side, and what it saw."""

    def __init__(self, cell: SimCell, bus: Bus, console: Console) -> None:
        self.cell, self.bus, self.console = cell, bus, console
        self.clients = CellClients.connect(bus, cell.cell, timeout_s=60.0)
        self.faults: list[tuple[float, DeviceError]] = []
        self.clients.on_fault(lambda fault: self.faults.append((time.monotonic(), fault)))
        self.clients.on_hold(lambda late: self.faults.append((time.monotonic(), late)))
        self.flange = Track(bus, bus.keys.sim_body("flange"), p.BodyPose)
        self.reports = Track(bus, bus.keys.state(self.clients.robot.device), p.RobotState)
        self.estops = bus.queue(bus.keys.estop(), p.EStop, capacity=100_000)
        self.robot_events = bus.queue(
            bus.keys.event(self.clients.robot.device), p.DeviceEvent, capacity=10_000
        )
        self._mover_thread: threading.Thread | None = None

    # -- setting up each case ----------------------------------------------------------------
    def fresh(self, seed: int) -> None:
        """Every agent up, the e-stop reset, the robot at its start, this bench's lease."""
        clients = self.clients
        if self._mover_thread is not None:  # the last case's move, held, may go on: let it end
            self._mover_thread.join(60.0)
        _wait(lambda: all(d.present for d in clients.devices), 60.0)
        sim = clients.sim
        assert sim is not None
        _wait(lambda: _try(lambda: sim.reset(seed)), 30.0)
        self.cell.reset_estop()
        _wait(lambda: not clients.plc.estop_status().active, 10.0)
        _wait(lambda: all(d.fault is None for d in clients.devices), 10.0)
        holder = clients.holder
        assert holder is not None
        if clients.robot.lease is None:
            _wait(lambda: _try(lambda: clients.robot.take_lease(holder)), 10.0)
        else:
            clients.robot.take_lease(holder)
        clients.tracker.start()  # a flood of stop commands may have stopped it
        _wait(lambda: _try(lambda: clients.tracker.wait_ok(5.0)), 30.0)
        self.faults.clear()
        _drain(self.estops)
        _drain(self.robot_events)
        self.flange.clear()
        self.reports.clear()

    def move(self) -> None:
        """Start the 0.3 m move and return once it has gone on for 0.5 s."""
        robot = self.clients.robot
        target = (
            Pose.from_translation([0.0, DISTANCE_M, 0.0]) @ robot.state().T_base_flange.to_pose()
        )

        def run() -> None:
            with contextlib.suppress(DeviceError):  # the fault under test ends it
                robot.move_l(target, speed_mps=SPEED_MPS, timeout_s=60.0)

        self._mover_thread = threading.Thread(target=run, daemon=True)
        self._mover_thread.start()
        _wait(lambda: robot.state().moving, 10.0)
        time.sleep(INTO_MOVE_S)

    def reported(self, t_fault: float, device: str | None = None) -> float | None:
        for t, fault in self.faults:
            if t >= t_fault and (device is None or fault.device == device):
                return t - t_fault
        return None

    def estop_raised(self, t_fault: float) -> float | None:
        for message in _drain(self.estops):
            if message.active and message.t_s >= t_fault:
                return message.t_s - t_fault
        return None

    def robot_stopped_itself(self, t_fault: float) -> float | None:
        for event in _drain(self.robot_events):
            stopped = event.code == "watchdog" or "vanished" in event.text
            if stopped and event.t_s >= t_fault:
                return event.t_s - t_fault
        return None

    # -- the faults ------------------------------------------------------------------------------
    def agent(self, name: str, sig: int, seed: int) -> FaultRow:
        label = f"{name} {signal.Signals(sig).name}"
        self.fresh(seed)
        self.move()
        t0 = time.monotonic()
        self.cell.kill(name, sig)
        time.sleep(WATCH_S)
        still, travel = self.flange.after(t0)
        row = FaultRow(label, self.reported(t0, name), still, travel)
        if name.startswith("robot/"):
            raised = self.estop_raised(t0)
            row.still_s = row.travel_m = None
            row.note = (
                "the simulated robot stops with its agent; "
                + (f"e-stop raised through the PLC after {raised * 1e3:.0f} ms"
                   if raised is not None else "no e-stop raised")
            )  # fmt: skip
        if sig == signal.SIGSTOP:
            self.cell.kill(name, signal.SIGCONT)
            if name.startswith(("robot/", "plc/")):
                self.cell.restart(name)  # its state and timers are a freeze behind
        else:
            self.cell.restart(name)
        return row

    def router(self, seed: int) -> FaultRow:
        self.fresh(seed)
        self.move()
        t0 = time.monotonic()
        self.cell.kill("router", signal.SIGKILL)
        time.sleep(WATCH_S)
        at_fault = self.reports.at(t0)
        self.cell.processes["router"] = spawn(
            router_command(self.cell.listen, self.cell.cell_file, self.cell.keys),
            self.cell.logs.get("router"),
        )
        robot = self.clients.robot

        def resting() -> bool:
            return not robot.wait_state_after(time.monotonic(), 2.0).moving

        _wait(lambda: _try(resting), 60.0)
        rest = robot.state().T_base_flange.position_m
        travel = None if at_fault is None else math.dist(at_fault, rest)
        note = "this bench is cut off too: travel from the robot's report after it reconnected"
        return FaultRow("router SIGKILL", self.reported(t0), None, travel, note)

    def controller(self, sig: int, seed: int) -> FaultRow:
        label = f"controller {signal.Signals(sig).name}"
        self.fresh(seed)
        self.clients.robot.release_lease()
        with open(Path(self.cell.directory or tempfile.gettempdir()) / "mover.log", "w") as log:
            mover = subprocess.Popen(
                [sys.executable, "-m", "cell.bench.mover", "--connect", self.cell.endpoint],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True,
            )  # fmt: skip
        try:
            assert mover.stdin is not None
            assert mover.stdout is not None
            if mover.stdout.readline().strip() != "ready":
                return FaultRow(label, note="the controller process did not connect")
            mover.stdin.write(f"move {DISTANCE_M} {SPEED_MPS}\n")
            mover.stdin.flush()
            if mover.stdout.readline().strip() != "moving":
                return FaultRow(label, note="the robot did not move")
            time.sleep(INTO_MOVE_S)
            t0 = time.monotonic()
            mover.send_signal(sig)
            time.sleep(WATCH_S)
            still, travel = self.flange.after(t0)
            return FaultRow(
                label, self.robot_stopped_itself(t0), still, travel, "reported by the robot"
            )
        finally:
            if sig == signal.SIGSTOP:
                mover.send_signal(signal.SIGCONT)
            mover.kill()
            mover.wait(10)

    @staticmethod
    def partition_alone() -> FaultRow:
        from cell.bench.netns import Network, netns_available
        from cell.bench.partition import run_partition

        missing = netns_available()
        if missing is not None:
            return FaultRow("network partition (controller cut off)", note=f"skipped: {missing}")
        network = Network.make()
        try:
            network.create(["controller"])
            logs = Path(tempfile.mkdtemp(prefix="cell-partition-"))
            result = run_partition(network, logs, speed_mps=SPEED_MPS)
        finally:
            network.delete()
        note = "network namespaces; travel from the robot's report after healing"
        if result.error is not None:
            note = f"error: {result.error} (logs in {result.logs})"
        return FaultRow("network partition (controller cut off)", None, None, result.travel_m, note)

    # -- the floods ------------------------------------------------------------------------------
    def flood(self, kind: str, key: str, payload: bytes, seconds: float, query: bool) -> FloodRow:
        row = FloodRow(kind, key, seconds)
        self.fresh(7)
        pids = {name: proc.pid for name, proc in self.cell.processes.items() if name != "router"}
        before = {name: _rss_kb(pid, "VmRSS") for name, pid in pids.items()}
        for pid in pids.values():
            _reset_peak(pid)
        with tempfile.NamedTemporaryFile(suffix=".payload") as file:
            file.write(payload)
            file.flush()
            command = [sys.executable, "-m", "cell.bench.flood", "--connect", self.cell.endpoint,
                       "--key", key, "--payload", file.name, "--seconds", str(seconds)]  # fmt: skip
            if query:
                command.append("--query")
            t0 = time.monotonic()
            done = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 120)
        time.sleep(SETTLE_S)  # what the flood left in the queues on its way out
        if done.returncode == 0 and done.stdout.strip():
            row.sent = int(json.loads(done.stdout.strip().splitlines()[-1])["sent"])
        growth = {name: (_rss_kb(pid, "VmHWM") - before[name]) / 1024 for name, pid in pids.items()}
        worst = max(growth, key=lambda n: growth[n])
        row.growth_mb, row.grown = growth[worst], worst
        seen = [f for t, f in self.faults if t >= t0]
        row.reaction = f"{type(seen[0]).__name__} {seen[0].device}" if seen else "none"
        try:
            self.fresh(8)
            start = self.clients.robot.state().T_base_flange.to_pose()
            self.clients.robot.move_l(Pose.from_translation([0, 0, 0.005]) @ start, speed_mps=0.05)
            self.clients.tracker.measure(samples=3, timeout_s=10.0)
            row.works = "yes"
        except Exception as exc:
            row.works = f"no: {exc}"[:80]
        return row


def _drain(queue: Queue[M]) -> list[M]:
    """Everything queued; what a flood made the queue drop is counted by the queue itself."""
    while True:
        try:
            return queue.drain()
        except QueueOverflowError:
            continue


def _wait(condition: Callable[[], object], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"not within {timeout_s:g} s")
        time.sleep(0.02)


def _try(action: Callable[[], object]) -> bool:
    try:
        result = action()
    except Exception:
        return False
    return result is not False


def _rss_kb(pid: int, field: str) -> int:
    with open(f"/proc/{pid}/status", encoding="ascii") as status:
        for line in status:
            if line.startswith(f"{field}:"):
                return int(line.split()[1])
    return 0


def _reset_peak(pid: int) -> None:
    try:
        with open(f"/proc/{pid}/clear_refs", "w", encoding="ascii") as refs:
            refs.write("5")  # the peak resident set (VmHWM) starts again from now
    except OSError:
        pass


AGENT_SEEDS = 30


def faults(bench: Bench) -> list[FaultRow]:
    rows: list[FaultRow] = []
    names = [n for n in bench.cell.processes if n != "router"]
    order = sorted(names, key=lambda n: (n.startswith("robot/"), n))  # the robot's last
    for index, name in enumerate(order):
        for sig in (signal.SIGKILL, signal.SIGSTOP):
            label = f"{name} {signal.Signals(sig).name}"
            rows.append(_guarded(label, bench.agent, name, sig, AGENT_SEEDS + index))
            _show(bench.console, rows[-1])
    for sig in (signal.SIGKILL, signal.SIGSTOP):
        rows.append(_guarded(f"controller {signal.Signals(sig).name}", bench.controller, sig, 50))
        _show(bench.console, rows[-1])
    rows.append(_guarded("router SIGKILL", bench.router, 51))
    _show(bench.console, rows[-1])
    return rows


def floods(bench: Bench, seconds: float) -> list[FloodRow]:
    keys = bench.bus.keys
    samples = _samples(bench.bus, [key for key, _ in p.streams(keys)], 1.5)
    cases: list[tuple[str, str, bytes, bool]] = [
        ("stream", key, samples.get(key) or p.encode(_example(model)), False)
        for key, model in p.streams(keys)
    ]
    devices = {d.device.kind: d.device for d in bench.clients.devices}
    cases += [
        ("query", keys.cmd(devices[kind], verb), p.encode(_example(command.request)), True)
        for (kind, verb), command in p.COMMANDS.items()
        if kind in devices
    ]
    cases += [
        ("query", keys.sim_cmd(verb), p.encode(_example(request)), True)
        for verb, (request, _) in p.SIM_COMMANDS.items()
    ]
    rows: list[FloodRow] = []
    for kind, key, payload, query in cases:
        try:
            row = bench.flood(kind, key, payload, seconds, query)
        except Exception as exc:  # one case that goes wrong costs its row, not the bench
            row = FloodRow(kind, key, seconds, reaction=f"error: {type(exc).__name__}: {exc}")
        rows.append(row)
        _show_flood(bench.console, row)
    return rows


STREAM_EXAMPLES: dict[type[BaseModel], BaseModel] = {
    p.DeviceEvent: p.DeviceEvent(t_s=0.0, text="flood"),
    p.Heartbeat: p.Heartbeat(seq=0, t_s=0.0, lease="x", holder="controller/flood"),
    p.ControllerEvent: p.ControllerEvent(p.RunFinished(t_s=0.0, run_id="r", status="completed")),
}
"""Streams the cell may not have published while the bench listened; the others are
flooded with a sample taken from the running cell."""


def _example(model: type[BaseModel]) -> BaseModel:
    if model in STREAM_EXAMPLES:
        return STREAM_EXAMPLES[model]
    assert issubclass(model, p.Message)
    return example_request(model)


def _samples(bus: Bus, keys: list[str], seconds: float) -> dict[str, bytes]:
    found: dict[str, bytes] = {}

    def keep(key: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            found.setdefault(key, sample.payload.to_bytes())

        return on_sample

    subscribers = [bus.session.declare_subscriber(k, keep(k)) for k in keys]
    time.sleep(seconds)
    for subscriber in subscribers:
        subscriber.undeclare()
    return found


def _guarded(label: str, case: Callable[..., FaultRow], *args: object) -> FaultRow:
    try:
        return case(*args)
    except Exception as exc:  # one case that goes wrong costs its row, not the bench
        return FaultRow(label, note=f"error: {type(exc).__name__}: {exc}"[:120])


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.0f}"


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.1f}"


def _show(console: Console, row: FaultRow) -> None:
    console.print(
        f"  {row.fault}: reported {_ms(row.reported_s)} ms, still {_ms(row.still_s)} ms, "
        f"travel {_mm(row.travel_m)} mm {row.note}",
        markup=False, soft_wrap=True,
    )  # fmt: skip


def _show_flood(console: Console, row: FloodRow) -> None:
    growth = "-" if row.growth_mb is None else f"{row.growth_mb:.1f} MB ({row.grown})"
    console.print(
        f"  {row.kind} {row.key}: {row.sent} sent in {row.seconds:g} s, peak growth {growth}, "
        f"reaction {row.reaction}, works after: {row.works}",
        markup=False, soft_wrap=True,
    )  # fmt: skip


def _tables(console: Console, fault_rows: list[FaultRow], flood_rows: list[FloodRow]) -> None:
    table = Table(title="Faults: the robot moving 0.3 m at 0.1 m/s, the fault 0.5 s into it")
    for column in ("fault", "reported ms", "still ms", "travel mm", "note"):
        table.add_column(column, justify="left" if column in ("fault", "note") else "right")
    for fault in fault_rows:
        table.add_row(
            fault.fault, _ms(fault.reported_s), _ms(fault.still_s), _mm(fault.travel_m), fault.note
        )
    if fault_rows:
        console.print(table)
    table = Table(title="Floods: one kind of message as fast as one process sends it")
    for column in ("kind", "key", "s", "sent", "peak growth MB", "agent", "reaction", "works"):
        table.add_column(
            column, justify="right" if column in ("s", "sent", "peak growth MB") else "left"
        )
    for flood in flood_rows:
        growth = "-" if flood.growth_mb is None else f"{flood.growth_mb:.1f}"
        sent = "-" if flood.sent is None else f"{flood.sent:,}"
        table.add_row(flood.kind, flood.key, f"{flood.seconds:g}", sent, growth, flood.grown,
                      flood.reaction, flood.works)  # fmt: skip
    if flood_rows:
        console.print(table)


def main(full: bool = False, console: Console | None = None, only: str | None = None) -> None:
    """Every fault, then every flood (2 s each, or 60 s with ``full``); print the tables.
    ``only``: ``faults`` or ``floods``, to run one half."""
    if only not in (None, "faults", "floods"):
        raise ValueError(f"only takes 'faults' or 'floods', not {only!r}")
    console = console or Console()
    flood_s = 60.0 if full else 2.0
    started = time.monotonic()
    length = "about 55 min" if full else "about 5 min"
    if only == "floods":
        length = "about 50 min" if full else "about 2 min"
    elif only == "faults":
        length = "about 3 min"
    console.print(
        f"cell bench faults: {'--full' if full else 'default'} run"
        f"{f', {only} only' if only else ''}, floods of {flood_s:g} s each ({length} in all "
        "on 2 cores)",
        markup=False,
    )
    fault_rows: list[FaultRow] = []
    flood_rows: list[FloodRow] = []
    with SimCell(seed=29) as cell, open_session(
        deploy_config("controller"), cell_id=cell.cell.id, name="bench", connect=[cell.endpoint]
    ) as bus:  # fmt: skip
        bench = Bench(cell, bus, console)
        if only != "floods":
            fault_rows = faults(bench)
        if only != "faults":
            flood_rows = floods(bench, flood_s)
        bench.clients.close()
    if only != "floods":
        fault_rows.append(_guarded("network partition (controller cut off)", Bench.partition_alone))
        _show(console, fault_rows[-1])
    _tables(console, fault_rows, flood_rows)
    console.print(f"cell bench faults: took {time.monotonic() - started:.0f} s", markup=False)
