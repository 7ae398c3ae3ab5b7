"""An emulated KUKA KR C4 running RSI: it sends ``<Rob>`` every cycle and takes ``<Sen>`` back.

Written apart from the driver (`devices.robot.rsi`): it shares no parsing or encoding
code with it. It reads the same configuration files with the standard library's
ElementTree, builds ``<Rob>`` with it, and plays the controller's part as the RSI
documentation and the public ``kuka_rsi_simulator`` describe it: an answer counts only
if it arrives within the cycle with the cycle's IPOC and the configured ``Sen Type``;
every other cycle is late (``Delay`` counts them) and adds nothing (HOLDON 0); more late
cycles in a row than the ETHERNET object's ``Timeout`` stop RSI, and so does a total
correction beyond POSCORRMON. Increments beyond a LIMIT object are cut to it, totals
beyond POSCORR's range are held at its edge, and each such event is recorded.

Corrections move the plant's set-point (POSCORR, RefCorrSys BASE): X Y Z in base axes,
A B C as Rz(A)·Ry(B)·Rx(C) turning the TCP about its point in base axes.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import select
import socket
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from tests.emulators.plant import SimRobotPlant

AXES = ("X", "Y", "Z", "A", "B", "C")
JOINTS = ("A1", "A2", "A3", "A4", "A5", "A6")


def _params(obj: ET.Element) -> dict[str, float]:
    out = {}
    for p in obj.iter():
        if p.tag.split("}")[-1] == "Parameter":
            with contextlib.suppress(KeyError, ValueError):
                out[p.attrib["Name"]] = float(p.attrib["ParamValue"])
    return out


@dataclass
class ControllerConfig:
    """What the emulated controller takes from its RSI files."""

    sentype: str
    port: int
    send: list[str]
    receive: dict[str, tuple[str, bool]]  # TAG -> (INDX, HOLDON)
    relative: bool
    timeout: int
    limits: dict[str, float]  # RKorr axis -> per-cycle bound (LIMIT objects)
    box: dict[str, tuple[float, float]]  # POSCORR: X/Y/Z -> (lower, upper) mm
    max_rot: float
    mon_trans: float
    mon_rot: float

    @classmethod
    def read(cls, ethernet: Path, context: Path, program: Path) -> ControllerConfig:
        root = ET.parse(ethernet).getroot()
        send = [e.attrib["TAG"] for e in root.find("SEND").iter("ELEMENT")]
        receive = {
            e.attrib["TAG"]: (e.attrib.get("INDX", ""), e.attrib.get("HOLDON", "0") == "1")
            for e in root.find("RECEIVE").iter("ELEMENT")
        }
        objects: dict[str, list[ET.Element]] = {}
        for obj in ET.parse(context).getroot().iter():
            if obj.tag.split("}")[-1] == "RSIObject":
                objects.setdefault(obj.attrib["ObjType"], []).append(obj)
        channel_of = {indx: tag for tag, (indx, _) in receive.items()}
        limits = {}
        for obj in objects.get("LIMIT", []):
            source = next(i for i in obj.iter() if i.tag.split("}")[-1] == "Input")
            tag = channel_of.get(source.attrib["OutIdx"], "")
            p = _params(obj)
            if tag.startswith("RKorr."):
                limits[tag[6:]] = min(-p["LowerLimit"], p["UpperLimit"])
        pos = _params(objects["POSCORR"][0])
        mon = _params(objects["POSCORRMON"][0])
        eth = _params(objects["ETHERNET"][0])
        mode = re.search(r"RSI_ON\s*\(\s*#(\w+)", program.read_text()).group(1)
        return cls(
            sentype=root.find("CONFIG/SENTYPE").text.strip(),
            port=int(root.find("CONFIG/PORT").text),
            send=send,
            receive=receive,
            relative=mode.upper() == "RELATIVE",
            timeout=int(eth["Timeout"]),
            limits=limits,
            box={a: (pos[f"LowerLim{a}"], pos[f"UpperLim{a}"]) for a in "XYZ"},
            max_rot=pos["MaxRotAngle"],
            mon_trans=mon["MaxTrans"],
            mon_rot=mon["MaxRotAngle"],
        )


def _kuka(T: NDArray[np.float64]) -> list[float]:
    """X Y Z (mm) A B C (°) of a 4×4 (m)."""
    a, b, c = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX", degrees=True)
    return [*(T[:3, 3] * 1e3).tolist(), float(a), float(b), float(c)]


@dataclass
class Cycle:
    ipoc: int
    sent_at: float
    answer_s: float | None = None  # from our send to the accepted answer
    values: dict[str, float] = field(default_factory=dict)


class KukaRsiController:
    """The emulated controller. ``driver`` is the driver's (ip, port); ``step`` runs one
    cycle in lock-step, `start` runs the real-time 4 ms loop on a thread."""

    def __init__(
        self,
        config: ControllerConfig,
        plant: SimRobotPlant,
        driver: tuple[str, int],
        bind: tuple[str, int] = ("127.0.0.1", 0),
        cycle_s: float = 0.004,
        ipoc_start: int = 1000,
    ) -> None:
        self.config = config
        self.plant = plant
        self.driver = driver
        self.cycle_s = cycle_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.ipoc = ipoc_start
        self.delay = 0  # late cycles so far (DEF_Delay)
        self.late_in_a_row = 0
        self.total = np.zeros(6)  # the correction applied so far (X Y Z mm, A B C °)
        self.cycles: list[Cycle] = []
        self.events: list[str] = []  # limits hit, IPOC or Type mismatches
        self.stopped: str | None = None
        self.mute = False  # stop sending (the robot's controller halted)
        self.late_answers = 0  # answers that came after their cycle
        self.priority = 0  # SCHED_FIFO priority of the real-time loop, 0: none
        self._sent: set[int] = set()
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()

    # -- one cycle -------------------------------------------------------------------------------
    def rob(self) -> bytes:
        T, T_set, q, q_set = self.plant.state()
        root = ET.Element("Rob", {"TYPE": "KUKA"})
        for tag in self.config.send:
            name = tag[4:] if tag.startswith("DEF_") else tag
            if name in ("RIst", "RSol"):
                values = _kuka(T if name == "RIst" else T_set)
                ET.SubElement(
                    root, name, {a: f"{v:.4f}" for a, v in zip(AXES, values, strict=True)}
                )
            elif name in ("AIPos", "ASPos"):
                angles = np.degrees(q if name == "AIPos" else q_set)
                ET.SubElement(
                    root, name, {a: f"{v:.4f}" for a, v in zip(JOINTS, angles, strict=True)}
                )
            elif name == "Delay":
                ET.SubElement(root, "Delay", {"D": str(self.delay)})
        ET.SubElement(root, "IPOC").text = str(self.ipoc)
        return ET.tostring(root)

    def _accept(self, data: bytes, ipoc: int) -> dict[str, float] | None:
        try:
            sen = ET.fromstring(data)
        except ET.ParseError:
            self.events.append("an answer that is not XML")
            return None
        if sen.tag != "Sen" or sen.attrib.get("Type") != self.config.sentype:
            self.events.append(f"an answer of type {sen.attrib.get('Type')!r}")
            return None
        answered = sen.findtext("IPOC")
        if answered is None or int(answered) != ipoc:
            if answered is not None and answered.isdigit() and int(answered) in self._sent:
                self.late_answers += 1  # an earlier cycle's answer, too late to count
            else:
                self.events.append(f"IPOC {answered} answered, never sent (now {ipoc})")
            return None
        values = {}
        for tag in self.config.receive:
            element, _, attribute = tag.partition(".")
            node = sen.find(element)
            if node is None:
                continue
            text = node.attrib.get(attribute) if attribute else node.text
            if text is not None:
                values[tag] = float(text)
        return values

    def _apply(self, values: dict[str, float] | None) -> None:
        config = self.config
        if values is None:
            increment = np.zeros(6)  # HOLDON 0: nothing this cycle
        else:
            raw = np.array([values.get(f"RKorr.{a}", 0.0) for a in AXES])
            increment = raw if config.relative else raw - self.total
            for i, a in enumerate(AXES):
                bound = config.limits.get(a, math.inf)
                if config.relative and abs(increment[i]) > bound + 1e-9:
                    self.events.append(f"LIMIT on RKorr.{a}: {increment[i]:.4f}")
                    increment[i] = math.copysign(bound, increment[i])
            if values.get("Stop", 0.0) >= 0.5:
                self.stopped = "the sensor sent Stop: RSI_MOVECORR ended"
        total = self.total + increment
        for i, a in enumerate("XYZ"):
            lower, upper = config.box[a]
            if not lower <= total[i] <= upper:
                self.events.append(f"POSCORR range on {a}: {total[i]:.3f} mm")
                total[i] = min(max(total[i], lower), upper)
        R_total = Rotation.from_euler("ZYX", total[3:], degrees=True)
        if R_total.magnitude() > math.radians(config.max_rot):
            self.events.append(f"POSCORR MaxRotAngle: {math.degrees(R_total.magnitude()):.3f}°")
            total[3:] = self.total[3:]
        if np.linalg.norm(total[:3]) > config.mon_trans or (
            math.degrees(Rotation.from_euler("ZYX", total[3:], degrees=True).magnitude())
            > config.mon_rot
        ):
            self.stopped = "POSCORRMON: the total correction is beyond its limits"
            return
        R_old = Rotation.from_euler("ZYX", self.total[3:], degrees=True).as_matrix()
        R_new = Rotation.from_euler("ZYX", total[3:], degrees=True).as_matrix()
        self.plant.correct((total[:3] - self.total[:3]) * 1e-3, R_new @ R_old.T)
        self.total = total

    def step(self, wait_s: float | None = None) -> Cycle:
        """Send this cycle's ``<Rob>``, take an answer until the cycle ends, move the plant."""
        wait = self.cycle_s if wait_s is None else wait_s
        cycle = Cycle(self.ipoc, time.perf_counter())
        self._sent.add(self.ipoc)
        self.sock.sendto(self.rob(), self.driver)
        deadline = cycle.sent_at + wait
        accepted = None
        while accepted is None:
            left = deadline - time.perf_counter()
            if left <= 0 or not select.select([self.sock], [], [], left)[0]:
                break
            data, _ = self.sock.recvfrom(65536)
            got = time.perf_counter()
            accepted = self._accept(data, self.ipoc)
            if accepted is not None:
                cycle.answer_s = got - cycle.sent_at
                cycle.values = accepted
        if accepted is None:
            self.delay += 1
            self.late_in_a_row += 1
            if self.late_in_a_row > self.config.timeout:
                self.stopped = f"{self.late_in_a_row} late answers in a row: RSI timeout"
        else:
            self.late_in_a_row = 0
        self._apply(accepted)
        self.plant.tick()
        self.cycles.append(cycle)
        self.ipoc += round(self.cycle_s * 1e3)
        return cycle

    # -- real time -------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="kuka-rsi", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        if self.priority:  # a robot controller is a real-time system
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        next_t = time.perf_counter()
        while not self._halt.is_set() and self.stopped is None:
            if self.mute:
                time.sleep(self.cycle_s)
                self.plant.tick()
                next_t = time.perf_counter()
                continue
            self.step(wait_s=max(next_t + self.cycle_s - time.perf_counter(), 0.0))
            next_t += self.cycle_s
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
        return self.delay

    def answer_times(self) -> NDArray[np.float64]:
        return np.array([c.answer_s for c in self.cycles if c.answer_s is not None])
