"""An emulated ABB controller running EGM position guidance: ``EgmRobot`` out, ``EgmSensor`` in.

Written apart from the driver (`devices.robot.egm`): it encodes and decodes with its own
wire codec (`tests.emulators.protowire`) from the field numbers of ABB's ``egm.proto``,
and takes its guards from the RAPID module the robot runs (``\\SampleRate``,
``\\CommTimeout``, ``\\MaxSpeedDeviation``, the convergence tolerance, ``\\CondTime``).
It plays the controller's part: each cycle it sends the plant's feedback and planned
pose with a new seqno; a sensor answer counts if it arrives within the cycle; the
planned pose it carries becomes the set-point (an axis asked to move faster than
MaxSpeedDeviation is held to it, and recorded); with no answer for CommTimeout EGM stops
with an error; converged for CondTime, ``EGMRunPose`` ends and the RAPID loop starts
it again.
"""

from __future__ import annotations

import math
import os
import re
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from tests.emulators import protowire as wire
from tests.emulators.plant import SimRobotPlant

MCI_ERROR, MCI_STOPPED, MCI_RUNNING = 1, 2, 3


@dataclass
class RapidGuards:
    sample_s: float
    comm_timeout_s: float
    max_speed_deg_s: float
    conv_mm: float
    conv_deg: float
    cond_time_s: float

    @classmethod
    def read(cls, module: Path) -> RapidGuards:
        text = module.read_text()

        def value(pattern: str) -> float:
            return float(re.search(pattern, text).group(1))

        return cls(
            sample_s=value(r"\\SampleRate:=(\d+)") * 1e-3,
            comm_timeout_s=value(r"\\CommTimeout:=([\d.]+)"),
            max_speed_deg_s=value(r"\\MaxSpeedDeviation:=([\d.]+)"),
            conv_mm=value(r"egm_conv_mm\s*:=\s*\[\s*-?[\d.]+\s*,\s*([\d.]+)\s*\]"),
            conv_deg=value(r"egm_conv_deg\s*:=\s*\[\s*-?[\d.]+\s*,\s*([\d.]+)\s*\]"),
            cond_time_s=value(r"\\CondTime:=([\d.]+)"),
        )


def _pose_fields(T: NDArray[np.float64]) -> list:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    p = T[:3, 3] * 1e3
    return [
        (1, [(1, float(p[0])), (2, float(p[1])), (3, float(p[2]))]),
        (2, [(1, float(w)), (2, float(x)), (3, float(y)), (4, float(z))]),
    ]


def _joints_fields(q: NDArray[np.float64]) -> list:
    return [(1, float(v)) for v in np.degrees(q)]


def _read_pose(data: bytes) -> NDArray[np.float64]:
    pose = wire.decode(data)
    pos = wire.decode(pose[1][0])
    orient = wire.decode(pose[2][0])
    x, y, z = (wire.doubles(pos[k])[0] for k in (1, 2, 3))
    u0, u1, u2, u3 = (wire.doubles(orient[k])[0] for k in (1, 2, 3, 4))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([u1, u2, u3, u0]).as_matrix()
    T[:3, 3] = np.array([x, y, z]) * 1e-3
    return T


@dataclass
class Cycle:
    seqno: int
    sent_at: float
    answer_s: float | None = None
    planned: NDArray[np.float64] | None = None
    path_corr: tuple[float, float, float] | None = None


@dataclass
class AbbEgmController:
    guards: RapidGuards
    plant: SimRobotPlant
    driver: tuple[str, int]
    bind: tuple[str, int] = ("127.0.0.1", 0)
    seqno: int = 1
    mci: int = MCI_RUNNING
    cycles: list[Cycle] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    stopped: str | None = None
    converged_s: float = 0.0
    restarts: int = 0
    late_answers: int = 0  # answers that came after their cycle
    priority: int = 0  # SCHED_FIFO priority of the real-time loop, 0: none
    _silent_s: float = 0.0

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(self.bind)
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._reference: NDArray[np.float64] | None = None
        self._guided_at: int | None = None  # seqno of the last reference taken

    def robot_message(self) -> bytes:
        T, T_set, q, q_set = self.plant.state()
        reference = self._reference
        converged = reference is not None and self._within(T, reference)
        fields = [
            (1, [(1, self.seqno), (2, int(time.monotonic() * 1e3) & 0xFFFFFFFF), (3, 2)]),
            (2, [(1, _joints_fields(q)), (2, _pose_fields(T))]),
            (3, [(1, _joints_fields(q_set)), (2, _pose_fields(T_set))]),
            (4, [(1, 1)]),  # motors on
            (5, [(1, self.mci)]),
            (6, bool(converged)),
            (8, [(1, 2)]),  # RAPID running
        ]
        return wire.encode(fields)

    def _within(self, T: NDArray[np.float64], reference: NDArray[np.float64]) -> bool:
        off = np.linalg.norm(T[:3, 3] - reference[:3, 3]) * 1e3
        angle = math.degrees(Rotation.from_matrix(T[:3, :3] @ reference[:3, :3].T).magnitude())
        return off <= self.guards.conv_mm and angle <= self.guards.conv_deg

    def _accept(self, data: bytes, seqno: int) -> Cycle | None:
        try:
            message = wire.decode(data)
            header = wire.decode(message[1][0])
        except (ValueError, KeyError, IndexError):
            self.events.append("an answer that is not an EGM sensor message")
            return None
        answered = header.get(1, [None])[0]
        if answered != seqno:
            if isinstance(answered, int) and 0 < answered < seqno:
                self.late_answers += 1  # an earlier cycle's answer, too late to count
            else:
                self.events.append(f"seqno {answered} answered, never sent (now {seqno})")
            return None
        mtype = header.get(3, [0])[0]
        cycle = Cycle(seqno, 0.0)
        if mtype == 3:
            planned = wire.decode(message[2][0])
            cycle.planned = _read_pose(planned[2][0])
        elif mtype == 4:
            corr = wire.decode(message[2][0])
            pos = wire.decode(corr[1][0])
            cycle.path_corr = tuple(wire.doubles(pos[k])[0] for k in (1, 2, 3))
        else:
            self.events.append(f"a sensor message of type {mtype}")
            return None
        return cycle

    def _guide(self, reference: NDArray[np.float64]) -> None:
        """The set-point to the sensor's pose, every axis within MaxSpeedDeviation."""
        robot = self.plant.robot
        _, T_set, _, q_set = self.plant.state()
        q_ref = robot.nominal.inverse_near(reference, robot.nominal.configuration(q_set), q_set)
        if q_ref is None:
            self.events.append("a planned pose out of reach")
            return
        # the set-point may move MaxSpeedDeviation × the time since the last reference
        cycles = self.seqno - self._guided_at if self._guided_at is not None else 1
        self._guided_at = self.seqno
        limit = math.radians(self.guards.max_speed_deg_s) * self.guards.sample_s * cycles
        step = np.abs(q_ref - q_set).max()
        if step > limit * 1.0001:
            axis = int(np.argmax(np.abs(q_ref - q_set))) + 1
            speed = math.degrees(step / (self.guards.sample_s * cycles))
            self.events.append(f"MaxSpeedDeviation: axis {axis} at {speed:.1f}°/s")
            q_ref = q_set + (q_ref - q_set) * (limit / step)
            reference = robot.nominal.forward_matrix(q_ref)
        dp = reference[:3, 3] - T_set[:3, 3]
        dR = reference[:3, :3] @ T_set[:3, :3].T
        self.plant.correct(dp, dR)

    def step(self, wait_s: float | None = None) -> Cycle:
        guards = self.guards
        wait = guards.sample_s if wait_s is None else wait_s
        sent = time.perf_counter()
        self.sock.sendto(self.robot_message(), self.driver)
        deadline = sent + wait
        accepted = None
        while accepted is None:
            left = deadline - time.perf_counter()
            if left <= 0 or not select.select([self.sock], [], [], left)[0]:
                break
            data, _ = self.sock.recvfrom(65536)
            got = time.perf_counter()
            accepted = self._accept(data, self.seqno)
            if accepted is not None:
                accepted.answer_s = got - sent
        cycle = accepted or Cycle(self.seqno, sent)
        cycle.sent_at = sent
        if accepted is None:
            self._silent_s += guards.sample_s
            if self._silent_s >= guards.comm_timeout_s and self.mci == MCI_RUNNING:
                self.mci = MCI_ERROR
                self.stopped = "EGM communication timeout: the sensor fell silent"
        else:
            self._silent_s = 0.0
            if self.mci == MCI_RUNNING and accepted.planned is not None:
                self._reference = accepted.planned
                self._guide(accepted.planned)
        T = self.plant.state()[0]
        if self._reference is not None and self._within(T, self._reference):
            self.converged_s += guards.sample_s
            if self.converged_s >= guards.cond_time_s and self.mci == MCI_RUNNING:
                self.restarts += 1  # EGMRunPose ended on CondTime; the RAPID loop restarts it
                self.converged_s = 0.0
        else:
            self.converged_s = 0.0
        self.plant.tick()
        self.cycles.append(cycle)
        self.seqno += 1
        return cycle

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="abb-egm", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        if self.priority:  # a robot controller is a real-time system
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        period = self.guards.sample_s
        next_t = time.perf_counter()
        while not self._halt.is_set() and self.stopped is None:
            self.step(wait_s=max(next_t + period - time.perf_counter(), 0.0))
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_t = time.perf_counter()

    def stop(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.sock.close()

    @property
    def late(self) -> int:
        return sum(1 for c in self.cycles if c.answer_s is None)

    def answer_times(self) -> NDArray[np.float64]:
        return np.array([c.answer_s for c in self.cycles if c.answer_s is not None])
