"""Dashboard benchmark: events per second it ingests, and its CPU per second of a running cell.

``ingest`` floods one kind of controller event through a loopback bus into an
in-process `Dashboard` that records to a file, and beside it (same run) feeds
the same payloads to the dashboard directly, without the bus, to separate the
bus hand-off from decoding and logging. ``cpu`` runs ``cell dashboard --save``
as its own process behind a router while a publisher plays a cell's traffic
(robot and tracker states at 250 Hz, PLC 100 Hz, modules and simulation truth,
controller events) and reads the dashboard process's CPU time from /proc.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rerun as rr
import zenoh
from rich.console import Console
from rich.table import Table

import cell
from cell import protocol as p
from cell.bus import EVENT, STREAM, Bus, free_endpoint, make_config, open_session
from cell.celldesc import load_cell
from cell.dashboard import (
    CellLayout,
    Dashboard,
    Sinks,
    close_recording,
    default_blueprint,
    open_recording,
)
from cell.dashboard.app import run_dashboard
from cell.dashboard.ingest import Arrival
from cell.geometry import Pose
from cell.kinematics import irb4400
from cell.pose_model import PoseModel

SECTIONS = ("ingest", "cpu")
PLAIN: dict[str, Any] = {"multicast_scouting": False}


def _pm(pose: Pose) -> PoseModel:
    return PoseModel.from_pose(pose)


def _iteration(i: int) -> p.CompensationIteration:
    B = Pose.from_euler_zyx([4.003, 0.3525, -0.288], 3.1516, -0.004, 0.006)
    L = B @ Pose.from_rotvec([1e-4 * math.sin(i), 2e-5, -3e-5], [1e-4, 0.0, 2e-4])
    R = B @ Pose.from_rotvec([5e-4, 0.0, 0.0], [0.0, 1e-3, 0.0])
    V = B @ L.inv()
    S = V @ R
    return p.CompensationIteration(
        t_s=float(i),
        run_id="bench",
        task_id="adjust-hexapod",
        point="capto",
        iteration=i % 3,
        B=_pm(B),
        L=_pm(L),
        R=_pm(R),
        S=_pm(S),
        V=_pm(V),
        eps_p_m=1.1e-4,
        eps_r_rad=2.2e-4,
        within_tolerance=False,
    )


TASKS = tuple(p.RunTask(id=f"task-{i}", kind="adjust", subject="hexapod-1") for i in range(10))
RUN = p.RunStarted(
    t_s=0.0, run_id="bench", tasks=TASKS, T_world_base=_pm(Pose.from_translation([5.2, 0, -1.2]))
)


def _task_event(i: int) -> p.Message:
    task = TASKS[(i // 2) % len(TASKS)].id
    if i % 2 == 0:
        return p.TaskStarted(t_s=float(i), run_id="bench", task_id=task, task_kind="adjust")
    return p.TaskFinished(t_s=float(i), run_id="bench", task_id=task, duration_s=1.0)


EVENTS: dict[str, Callable[[int], p.Message]] = {
    "CompensationIteration": _iteration,
    "TaskStarted/TaskFinished": _task_event,
    "DeviationSample": lambda i: p.DeviationSample(
        t_s=float(i),
        run_id="bench",
        task_id="drill-h1",
        point="bushing",
        phase="feed",
        B=_pm(Pose.from_translation([4.1, -0.2, -0.4])),
        L=_pm(Pose.from_translation([4.1 + 1e-5 * math.sin(i), -0.2, -0.4])),
    ),
}


def _dashboard(path: Path) -> tuple[Dashboard, rr.RecordingStream]:
    layout = CellLayout.from_description(load_cell())
    rec, _ = open_recording(Sinks(save=path), default_blueprint(layout), recording_id="bench")
    return Dashboard(rec, layout), rec


def _direct(kind: str, count: int, path: Path) -> float:
    """Events per second through `Dashboard.handle` alone (decode, timeline, Rerun logs)."""
    dashboard, rec = _dashboard(path)
    dashboard.start()
    key = p.Keys("lab").controller_event()
    dashboard.handle(Arrival("controller", key, p.encode(RUN), time.time()))
    arrivals = [
        Arrival("controller", key, p.encode(EVENTS[kind](i)), time.time()) for i in range(count)
    ]
    start = time.perf_counter()
    for arrival in arrivals:
        dashboard.handle(arrival)
    elapsed = time.perf_counter() - start
    close_recording(rec)
    return count / elapsed


def _through_bus(kind: str, count: int, path: Path) -> tuple[float, int]:
    """Events per second from the first put to the last one handled, through a loopback bus."""
    endpoint = free_endpoint()
    with (
        open_session(listen=[endpoint], name="controller", **PLAIN) as publisher,
        open_session(connect=[endpoint], name="dashboard", **PLAIN) as bus,
    ):
        dashboard, rec = _dashboard(path)
        stop = threading.Event()
        worker = threading.Thread(target=run_dashboard, args=(bus, dashboard, stop))
        worker.start()
        publisher.wait_for(p.DeviceId("dashboard", "dashboard"), 10.0)
        messages = [EVENTS[kind](i) for i in range(count)]
        key = publisher.keys.controller_event()
        publisher.put(key, RUN, EVENT)
        while dashboard.timeline.run_id != RUN.run_id:
            time.sleep(0.001)
        base = dashboard.stats.events
        start = time.perf_counter()
        for message in messages:
            publisher.put(key, message, EVENT)
        deadline = time.monotonic() + 120.0
        while dashboard.stats.events - base < count and time.monotonic() < deadline:
            time.sleep(0.001)
        elapsed = time.perf_counter() - start
        received = dashboard.stats.events - base
        stop.set()
        worker.join(30.0)
        close_recording(rec)
    return received / elapsed, received


def ingest(console: Console, count: int) -> None:
    table = Table(
        title=f"Dashboard ingest: events/s ({count} events of each kind, recorded to .rrd)"
    )
    for column in ("event", "direct (decode + log)", "through the bus", "bus / direct", "received"):
        table.add_column(column, justify="right")
    with tempfile.TemporaryDirectory() as folder:
        for n, kind in enumerate(EVENTS):
            direct = _direct(kind, count, Path(folder) / f"direct-{n}.rrd")
            bus, received = _through_bus(kind, count, Path(folder) / f"bus-{n}.rrd")
            table.add_row(
                kind, f"{direct:,.0f}", f"{bus:,.0f}", f"{bus / direct:.2f}", f"{received}/{count}"
            )
    console.print(table)


# -- CPU per second of a running cell ----------------------------------------------------


class _CellTraffic:
    """Publishes a cell's streams at their rates, and a compensation iteration every 0.5 s."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.arm = irb4400()
        self.keys = bus.keys
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _messages(self, tick: int, t: float) -> list[tuple[str, p.Message, bool]]:
        keys = self.keys
        out: list[tuple[str, p.Message, bool]] = []
        q = [0.3 * math.sin(0.5 * t), 0.2, 0.1 * math.cos(0.3 * t), 0.0, 0.6, 0.0]
        T_base_flange = self.arm.forward(q)
        flange = _pm(T_base_flange)
        world = _pm(Pose.from_translation([5.2, 0.0, -1.2]) @ T_base_flange)
        if tick % 4 == 0:  # 250 Hz of a 1 kHz tick
            out.append(
                (
                    keys.state(p.DeviceId("robot", "r1")),
                    p.RobotState(
                        seq=tick,
                        t_s=t,
                        T_base_flange=flange,
                        joints_rad=q,
                        moving=True,
                        settled=False,
                    ),
                    False,
                )
            )
            out.append(
                (
                    keys.state(p.DeviceId("tracker", "t1")),
                    p.TrackerSample(
                        seq=tick,
                        t_s=t,
                        target="R1",
                        mode="6dof",
                        status="ok",
                        T_world_reflector=world,
                    ),
                    False,
                )
            )
        if tick % 10 == 0:
            out.append(
                (
                    keys.state(p.DeviceId("plc", "p1")),
                    p.ProcessImage(seq=tick, t_s=t, outputs={"spindle_on": False}),
                    False,
                )
            )
        if tick % 20 == 0:
            for body in ("flange", "reflector", "hexapod-1.capto", "pogo-1.capto"):
                out.append(
                    (
                        keys.sim_body(body),
                        p.BodyPose(seq=tick, t_s=t, body=body, T_world_body=world),
                        False,
                    )
                )
        if tick % 100 == 0:
            for module, kind in (("hexapod-1", "hexapod"), ("pogo-1", "pogo")):
                out.append(
                    (
                        keys.state(p.DeviceId("module", module)),
                        p.ModuleState(
                            seq=tick, t_s=t, id=module, kind=kind, locked=True, docked=False
                        ),
                        False,
                    )
                )
        if tick % 500 == 0:
            out.append((keys.controller_event(), _iteration(tick), True))
        return out

    def _run(self) -> None:
        start = time.monotonic()
        tick = 0
        while not self.stop.is_set():
            t = tick / 1000.0
            delay = start + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for key, message, event in self._messages(tick, t):
                self.bus.put(key, message, EVENT if event else STREAM)
                self.sent += 1
            tick += 1


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
        fields = stat.read().rsplit(") ", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu(console: Console, duration_s: float, rates: list[float]) -> None:
    table = Table(
        title=f"cell dashboard --save: CPU per second of a running cell ({duration_s:g} s each)"
    )
    for column in ("3D frame rate", "messages/s published", "dashboard CPU", ".rrd per s of cell"):
        table.add_column(column, justify="right")
    endpoint = free_endpoint()
    router = zenoh.open(make_config(mode="router", listen=[endpoint], **PLAIN))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(Path(cell.__file__).resolve().parents[1]), env.get("PYTHONPATH")])
    )
    try:
        with (
            open_session(mode="client", connect=[endpoint], name="controller", **PLAIN) as bus,
            tempfile.TemporaryDirectory() as folder,
        ):
            for rate in rates:
                path = Path(folder) / f"cpu-{rate:g}.rrd"
                name = f"bench-{rate:g}".replace(".", "-")
                dashboard = subprocess.Popen(
                    [sys.executable, "-m", "cell", "dashboard", "--connect", endpoint, "--save",
                     str(path), "--rate", str(rate), "--name", name, "--linger", "0"],
                    stdout=subprocess.DEVNULL,
                    env=env,
                )  # fmt: skip
                try:
                    bus.wait_for(p.DeviceId("dashboard", name), 60.0)
                    traffic = _CellTraffic(bus)
                    started = time.monotonic()
                    traffic.thread.start()
                    time.sleep(1.0)  # past the first frames
                    cpu0, sent0, t0 = _cpu_s(dashboard.pid), traffic.sent, time.monotonic()
                    time.sleep(duration_s)
                    cpu1, sent1, t1 = _cpu_s(dashboard.pid), traffic.sent, time.monotonic()
                    traffic.stop.set()
                    traffic.thread.join(5.0)
                    stopped = time.monotonic()
                finally:
                    dashboard.terminate()
                    dashboard.wait(30.0)
                elapsed = t1 - t0
                table.add_row(
                    f"{rate:g} Hz",
                    f"{(sent1 - sent0) / elapsed:,.0f}",
                    f"{100.0 * (cpu1 - cpu0) / elapsed:.1f} % of a core",
                    f"{path.stat().st_size / (stopped - started) / 1e3:,.0f} kB/s",
                )
    finally:
        router.close()
    console.print(table)


def main(sections: list[str], events: int, duration_s: float, rates: list[float]) -> None:
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise ValueError(f"unknown section {', '.join(unknown)}: choose from {', '.join(SECTIONS)}")
    console = Console(width=110)
    console.print(f"{os.cpu_count()} CPUs; figures include whatever else runs on them")
    if "ingest" in sections:
        ingest(console, events)
    if "cpu" in sections:
        cpu(console, duration_s, rates)
