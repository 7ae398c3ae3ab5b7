"""``cell bench driver``: the RSI or EGM driver under a robot that sends every cycle, for a minute.

The robot side is a separate process (a robot controller is another machine: it must not
share the driver's interpreter), and so is the robot agent with its driver, as ``cell agent
robot`` runs it: on an absolute 4 ms schedule it sends ``<Rob>`` or
``EgmRobot`` to the driver on loopback, matches each answer to its cycle by IPOC / seqno,
and moves its reported pose by the corrections, so that the driver's motions finish. An
answer counts late if it arrives after the next cycle's message has gone, missing if it
never arrives. The driver runs as in a cell: behind the robot agent on a zenoh bus
through a router, beside the simulated PLC's agent (its e-stop heartbeat, reset), and a
client on the bus (this process) takes the cell's lease and commands small MoveL motions back
to back for the whole run, counting any it had refused; the time from a command's query to
the robot side's first cycle whose answer moves it is the command's latency. Every instant
is CLOCK_MONOTONIC, which the processes share. The load average is printed with the
tables: measure on a quiet machine.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import re
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["DriverBench", "main", "run"]

_IPOC = re.compile(rb"<IPOC>(\d+)</IPOC>")
_RKORR = re.compile(rb'<RKorr X="([-\d.]+)" Y="([-\d.]+)" Z="([-\d.]+)"')


@dataclass
class DriverBench:
    protocol: str
    duration_s: float
    cycle_s: float
    cycles: int
    answer_s: NDArray[np.float64]  # robot side: send → answer, the answered cycles
    late: int  # answered after the next cycle's message went out
    missing: int  # never answered
    driver_answer_s: NDArray[np.float64]  # driver side: arrival → answer sent
    driver_late: int
    driver_garbage: int
    command_s: NDArray[np.float64]  # bus command → first correction on the wire
    commands: int  # MoveLs commanded over the bus while the cycles were timed
    refused: list[str]  # why a command was refused, one entry per refusal
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]
    priority: int


def _rob(ipoc: int, pose: list[float], joints: list[float]) -> bytes:
    x, y, z, a, b, c = pose
    axes = " ".join(f'A{i + 1}="{v:.4f}"' for i, v in enumerate(joints))
    frame = f'X="{x:.4f}" Y="{y:.4f}" Z="{z:.4f}" A="{a:.4f}" B="{b:.4f}" C="{c:.4f}"'
    return (
        f'<Rob TYPE="KUKA"><RIst {frame}/><RSol {frame}/><AIPos {axes}/><ASPos {axes}/>'
        f'<Delay D="0"/><IPOC>{ipoc}</IPOC></Rob>'
    ).encode()


def _robot_side(
    protocol: str,
    driver: tuple[str, int],
    start: dict[str, Any],
    cycle_s: float,
    duration_s: float,
    conn: Any,
) -> None:
    """The robot controller's side, in its own process: send, match, move, record."""
    from devices.robot import egm_pb2 as pb

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    from devices.robot.driver_config import raise_priority

    raise_priority(int(start.get("priority", 0)))
    pose = list(start["pose"])  # RSI: X Y Z mm, A B C °; EGM: x y z mm, u0..u3
    joints = list(start["joints_deg"])
    n = int(duration_s / cycle_s)
    sent = np.zeros(n)
    answered = np.full(n, np.nan)
    onsets: list[float] = []
    moving = False
    t0 = time.monotonic() + 0.05
    for k in range(n):
        due = t0 + k * cycle_s
        while True:  # sleep to just before the instant, then spin (the robot's clock is exact)
            left = due - time.monotonic()
            if left <= 0:
                break
            if left > 0.0005:
                time.sleep(left - 0.0004)
        ipoc = 1000 + 4 * k
        if protocol == "rsi":
            message = _rob(ipoc, pose, joints)
        else:
            robot = pb.EgmRobot()
            robot.header.seqno, robot.header.tm = k + 1, int(due * 1e3) & 0xFFFFFFFF
            robot.header.mtype = pb.EgmHeader.MSGTYPE_DATA
            for part in (robot.feedBack, robot.planned):
                part.joints.joints.extend(joints)
                c = part.cartesian
                c.pos.x, c.pos.y, c.pos.z = pose[:3]
                c.orient.u0, c.orient.u1, c.orient.u2, c.orient.u3 = pose[3:]
            robot.mciState.state = pb.EgmMCIState.MCI_RUNNING
            robot.motorState.state = pb.EgmMotorState.MOTORS_ON
            message = robot.SerializeToString()
        sock.sendto(message, driver)
        sent[k] = time.monotonic()
        next_due = t0 + (k + 1) * cycle_s
        # take answers until the next cycle is due
        while time.monotonic() < next_due - 0.0002:
            try:
                data, _ = sock.recvfrom(65536)
            except BlockingIOError:
                time.sleep(0.00005)
                continue
            got = time.monotonic()
            moved = False
            if protocol == "rsi":
                found = _IPOC.search(data)
                index = (int(found.group(1)) - 1000) // 4 if found else -1
                r = _RKORR.search(data)
                if r and 0 <= index < n:
                    step = [float(v) for v in r.groups()]
                    moved = any(step)
                    pose[0] += step[0]
                    pose[1] += step[1]
                    pose[2] += step[2]
            else:
                sensor = pb.EgmSensor.FromString(data)
                index = sensor.header.seqno - 1
                p = sensor.planned.cartesian
                new = [
                    p.pos.x,
                    p.pos.y,
                    p.pos.z,
                    p.orient.u0,
                    p.orient.u1,
                    p.orient.u2,
                    p.orient.u3,
                ]
                moved = max(abs(a - b) for a, b in zip(new, pose, strict=True)) > 1e-6
                pose = new
            if 0 <= index < n and math.isnan(answered[index]):
                answered[index] = got
            if moved and not moving:
                onsets.append(got)
            moving = moved
    # answers still in flight after the last cycle
    end = time.monotonic() + 0.05
    while time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(65536)
        except BlockingIOError:
            time.sleep(0.001)
    sock.close()
    conn.send({"sent": sent, "answered": answered, "onsets": np.array(onsets)})
    conn.close()


def _agent_side(protocol: str, config: str, endpoint: str, conn: Any) -> None:
    """The robot agent with the protocol's driver, in its own process, until told to stop."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell
    from cell.protocol import DeviceId
    from devices.drivers import DriverContext, DriverRegistry
    from devices.robot.agent import RobotAgent

    cell = load_cell()
    device = DeviceId("robot", cell.robot.id)
    with open_session(
        deploy_config("robot"), cell_id=cell.id, name=str(device), connect=[endpoint]
    ) as bus:
        driver = (
            DriverRegistry.default()
            .get("robot", protocol)
            .build(DriverContext(bus, device, cell, Path(config)))
        )
        agent = RobotAgent(bus, device, driver)
        agent.start()
        conn.send((driver.address, driver.cycle_s))
        conn.recv()
        stats = driver.stats
        conn.send((np.array(stats.samples), stats.late, stats.garbage))
        agent.close()


def _plc_side(endpoint: str, conn: Any) -> None:
    """The simulated PLC's agent, reset by the bench's operator, until told to stop."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import cell_devices, load_cell
    from devices.process import build_agent

    cell = load_cell()
    device = next(d for d in cell_devices(cell) if d.kind == "plc")
    with open_session(
        deploy_config("plc"), cell_id=cell.id, name=str(device), connect=[endpoint]
    ) as bus:
        agent = build_agent(bus, "plc", device.id, cell, "sim")
        agent.start()
        agent.panel_reset("bench operator")  # type: ignore[attr-defined]  # starts latched
        conn.send("ready")
        conn.recv()
        agent.close()


def _first_motion(robot: Any, T_start: NDArray[np.float64], timeout_s: float = 20.0) -> None:
    """Command until the robot agent accepts a MoveL: the PLC's reset reaches it on the next
    e-stop heartbeat. Raises `RuntimeError` with the last refusal when it never does."""
    from cell.geometry import Pose

    deadline, reason = time.monotonic() + timeout_s, ""
    while time.monotonic() < deadline:
        try:
            robot.move_l(Pose.from_matrix(T_start), speed_mps=0.02, timeout_s=10.0)
            return
        except Exception as exc:  # refused until the e-stop clears
            reason = str(exc)
            time.sleep(0.1)
    raise RuntimeError(f"the robot agent refused every MoveL for {timeout_s:g} s: {reason}")


def _files(protocol: str, where: Path, port: int, priority: int) -> Path:
    """The shipped robot-side files and driver config on a loopback port."""
    if protocol == "rsi":
        from devices.robot.rsi import SHIPPED

        shutil.copytree(SHIPPED, where, dirs_exist_ok=True)
        ethernet = where / "cell_rsi_ethernet.xml"
        text = ethernet.read_text().replace("192.168.1.10", "127.0.0.1")
        ethernet.write_text(text.replace("49152", str(port)))
        config = where / "rsi.toml"
        text = config.read_text().replace('listen = "0.0.0.0"', 'listen = "127.0.0.1"')
        config.write_text(text)
        table = "[rsi]"
    else:
        from devices.robot.egm import SHIPPED

        shutil.copytree(SHIPPED, where, dirs_exist_ok=True)
        config = where / "egm.toml"
        text = config.read_text().replace('listen = "0.0.0.0"', 'listen = "127.0.0.1"')
        config.write_text(text.replace("port = 6510", f"port = {port}"))
        table = "[egm]"
    text = re.sub(r"(?m)^priority = .*$", "", config.read_text())
    config.write_text(text.replace(table, f"{table}\npriority = {priority}", 1))
    return config


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(protocol: str, duration_s: float = 60.0, priority: int = 20) -> DriverBench:
    """One run: the robot side for ``duration_s``, the agent stack commanding MoveLs."""
    from cell.bus import deploy_config, free_endpoint, open_session
    from cell.celldesc import load_cell
    from cell.clients.cell import controller_id
    from cell.clients.robot import Robot
    from cell.geometry import Pose
    from devices.sim.world import READY_T_BASE_FLANGE

    if protocol not in ("rsi", "egm"):
        raise ValueError(f"protocol must be rsi or egm, got {protocol!r}")
    cell = load_cell()
    from cell.protocol import DeviceId
    from cell.robots import robot_model

    device = DeviceId("robot", cell.robot.id)
    arm = robot_model(cell.robot)
    T_start = READY_T_BASE_FLANGE.matrix
    q_start = arm.inverse(READY_T_BASE_FLANGE)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        config = _files(protocol, Path(tmp), _free_port(), priority)
        if protocol == "rsi":
            from devices.robot.rsi import matrix_abc

            a, b, c = matrix_abc(T_start[:3, :3])
            pose = [*(T_start[:3, 3] * 1e3).tolist(), a, b, c]
        else:
            from devices.robot.egm import matrix_quaternion

            pose = [*(T_start[:3, 3] * 1e3).tolist(), *matrix_quaternion(T_start[:3, :3])]
        endpoint = free_endpoint()
        spawn = mp.get_context("spawn")
        with (
            open_session(name="router", mode="router", listen=[endpoint], multicast_scouting=False),
            open_session(
                deploy_config("controller"), cell_id=cell.id, name="bench", connect=[endpoint]
            ) as bus,
        ):
            # the robot agent with its driver in its own process, as `cell agent robot` runs it
            agent_pipe, agent_end = spawn.Pipe()
            agent = spawn.Process(
                target=_agent_side, args=(protocol, str(config), endpoint, agent_end), daemon=True
            )
            agent.start()
            address, cycle_s = agent_pipe.recv()
            parent, child = spawn.Pipe()
            start = {"pose": pose, "joints_deg": np.degrees(q_start).tolist(), "priority": priority}
            side = spawn.Process(
                target=_robot_side,
                args=(protocol, address, start, cycle_s, duration_s, child),
                daemon=True,
            )
            side.start()
            # the PLC's e-stop heartbeat, reset, and the cell's lease: without them the
            # robot agent refuses every motion
            plc_pipe, plc_end = spawn.Pipe()
            plc = spawn.Process(target=_plc_side, args=(endpoint, plc_end), daemon=True)
            plc.start()
            plc_pipe.recv()
            robot = Robot(bus, device)
            robot.setup(30.0)
            holder = controller_id()
            bus.declare_alive(holder)
            robot.take_lease(holder, "bench-driver")
            _first_motion(robot, T_start)
            commands: list[float] = []
            refused: list[str] = []
            sign = 1.0
            end = time.monotonic() + duration_s - 1.0
            time.sleep(0.5)
            while time.monotonic() < end:
                target = T_start.copy()
                target[2, 3] += sign * 0.001
                commands.append(time.monotonic())
                try:  # a refused move still timed its command
                    robot.move_l(Pose.from_matrix(target), speed_mps=0.02, timeout_s=10.0)
                except Exception as exc:
                    refused.append(str(exc))
                sign = -sign
                time.sleep(0.02 + 0.03 * np.random.default_rng(len(commands)).random())
            result = parent.recv()
            side.join(10.0)
            robot.release_lease()
            robot.close()
            plc_pipe.send("stop")
            plc.join(10.0)
            agent_pipe.send("stop")
            driver_answers, driver_late, garbage = agent_pipe.recv()
            agent.join(10.0)
    sent, answered, onsets = result["sent"], result["answered"], result["onsets"]
    got = ~np.isnan(answered)
    answer = answered[got] - sent[got]
    late = int(np.sum(answered[:-1][got[:-1]] > sent[1:][got[:-1]]))  # after the next send
    latencies = []
    for t in commands:
        later = onsets[onsets >= t]
        if later.size:
            latencies.append(float(later[0] - t))
    return DriverBench(
        protocol=protocol,
        duration_s=duration_s,
        cycle_s=cycle_s,
        cycles=int(sent.size),
        answer_s=answer,
        late=late,
        missing=int((~got).sum()),
        driver_answer_s=driver_answers,
        driver_late=driver_late,
        driver_garbage=garbage,
        command_s=np.array(latencies),
        commands=len(commands),
        refused=refused,
        load_before=load_before,
        load_after=os.getloadavg(),
        priority=priority,
    )


def _ms(values: NDArray[np.float64], q: float | None) -> str:
    if values.size == 0:
        return "-"
    return f"{(np.max(values) if q is None else np.percentile(values, q)) * 1e3:.3f}"


def main(protocol: str, duration_s: float = 60.0, priority: int = 20) -> DriverBench:
    from rich.console import Console
    from rich.table import Table

    result = run(protocol, duration_s, priority)
    console = Console()
    name = "KUKA RSI" if protocol == "rsi" else "ABB EGM"
    title = (
        f"{name} driver, {result.duration_s:g} s at {result.cycle_s * 1e3:g} ms, "
        f"{result.cycles} cycles, real-time priority {result.priority or 'none'}; load average "
        f"{result.load_before[0]:.2f} before, {result.load_after[0]:.2f} after"
    )
    table = Table(title=title)
    for column in ("", "p50 ms", "p99 ms", "p99.9 ms", "max ms", "n"):
        table.add_column(column, justify="right")
    rows = [
        ("answer, robot side (send → answer)", result.answer_s),
        ("answer, driver side (arrival → sent)", result.driver_answer_s),
        ("bus command → first correction", result.command_s),
    ]
    for label, values in rows:
        table.add_row(
            label, _ms(values, 50), _ms(values, 99), _ms(values, 99.9), _ms(values, None),
            str(values.size),
        )  # fmt: skip
    console.print(table)
    counts = Table(title="Late and missing answers (goal: ≤ 0.1 % late, none missing)")
    for column in ("", "count", "share"):
        counts.add_column(column, justify="right")
    share = lambda n: f"{100.0 * n / max(result.cycles, 1):.3f} %"  # noqa: E731
    counts.add_row("late (after the next cycle's message)", str(result.late), share(result.late))
    counts.add_row("missing (never answered)", str(result.missing), share(result.missing))
    counts.add_row(
        f"late by the driver's count (> {result.cycle_s * 500:g} ms)",
        str(result.driver_late), share(result.driver_late),
    )  # fmt: skip
    console.print(counts)
    refusals = f"; {len(result.refused)} refused" if result.refused else ", none refused"
    console.print(f"bus commands: {result.commands} MoveLs{refusals}")
    if result.refused:
        console.print(f"first refusal: {result.refused[0]}")
    return result
