"""The KUKA RSI driver: the robot's ``<Rob>`` every 4 (or 12) ms, the driver's ``<Sen>`` back.

The KR C4 runs the shipped KRL program (``devices/robot/kuka/cell_rsi.src``): a start
pose, then ``RSI_MOVECORR()``, the sensor-guided motion in which the robot goes only
where the corrections take it. Every interpolation cycle its RSI Ethernet object sends
``<Rob TYPE="KUKA">`` with the elements of the Ethernet configuration's ``<SEND>``
(``RIst``/``RSol`` X Y Z A B C in mm and °, ``AIPos``/``ASPos`` A1-A6 in °, ``Delay D``,
``IPOC``); the driver answers within the cycle ``<Sen Type="SENTYPE">`` with the
``<RECEIVE>`` elements: ``RKorr`` X Y Z A B C (or ``AK`` A1-A6), the user elements, and
the echoed ``IPOC``. The configuration files are the controller's own
(`devices.robot.rsi_config`), so the two sides cannot disagree.

The correction is the set-point's offset from where RSI started (``RSol`` of the first
``<Rob>``): every motion, and the real-time loop's correction on top, is streamed as it
(`devices.robot.setpoints`). Convention (POSCORR, ``RefCorrSys`` BASE): the position
offset is added in base axes; ``A B C`` (KUKA's Z-Y-X angles) turn the TCP about its own
point, in base axes: R = R_ABC · R_start. In ``RSI_ON(#RELATIVE)`` the answer carries the
increment of each of the six numbers since the last answer (zero: hold); in
``#ABSOLUTE`` their totals. Corrections stay within the context's POSCORR / POSCORRMON
limits and the driver's per-cycle step. A late answer is one sent more than
``late_after_ms`` after its ``<Rob>`` arrived; the robot's own count (``Delay``) is
followed too, and in relative mode an increment the robot dropped is sent again.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree
from numpy.typing import NDArray

from cell.kinematics import SerialArm, UnreachableError
from devices.robot.driver import RobotCycle
from devices.robot.driver_config import DriverTable, raise_priority
from devices.robot.rsi_config import (
    CORRECTION_AXES,
    JOINT_AXES,
    RsiConfig,
    RsiConfigError,
    load_rsi_config,
)
from devices.robot.setpoints import Limits, Motion
from devices.robot.streaming import Settle, StreamingDriver

__all__ = ["RsiDriver", "RsiSettings", "abc_matrix", "load_rsi_settings", "matrix_abc"]

SHIPPED = Path(__file__).resolve().parent / "kuka"
"""The shipped robot-side files: KRL program, RSI Ethernet and context configuration."""

_DEG = math.pi / 180.0
_MARGIN = 0.98  # stay this far inside the controller's own limits


def abc_matrix(a_deg: float, b_deg: float, c_deg: float) -> NDArray[np.float64]:
    """KUKA's A, B, C (°): R = Rz(A)·Ry(B)·Rx(C)."""
    ca, sa = math.cos(a_deg * _DEG), math.sin(a_deg * _DEG)
    cb, sb = math.cos(b_deg * _DEG), math.sin(b_deg * _DEG)
    cc, sc = math.cos(c_deg * _DEG), math.sin(c_deg * _DEG)
    return np.array(
        [
            [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
            [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
            [-sb, cb * sc, cb * cc],
        ]
    )


def matrix_abc(R: NDArray[np.float64]) -> tuple[float, float, float]:
    """The KUKA A, B, C (°) of a rotation matrix (B in [−90°, 90°])."""
    b = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    a = math.atan2(R[1, 0], R[0, 0])
    c = math.atan2(R[2, 1], R[2, 2])
    return a / _DEG, b / _DEG, c / _DEG


def _frame(values: tuple[float, ...]) -> NDArray[np.float64]:
    """A KUKA frame (X Y Z mm, A B C °) as a 4×4 (m)."""
    T = np.eye(4)
    T[:3, :3] = abc_matrix(values[3], values[4], values[5])
    T[:3, 3] = np.array(values[:3]) * 1e-3
    return T


@dataclass(frozen=True)
class RsiSettings:
    """The driver's configuration: the controller's RSI files and the driver's own choices."""

    config: RsiConfig
    listen: str
    cycle_s: float
    late_after_s: float
    step_mm: float
    step_deg: float
    correction_mm: float
    correction_deg: float
    accel_mps2: float
    settle: Settle
    silence_s: float
    T_rist_flange: NDArray[np.float64]
    user: dict[str, float] = field(default_factory=dict)
    priority: int = 0  # SCHED_FIFO priority of the socket thread, 0: none
    source: Path | None = None


def load_rsi_settings(path: str | Path) -> RsiSettings:
    """Read the driver's TOML (its ``[rsi]`` table); files in it are relative to it."""
    known = (
        "ethernet", "context", "program", "mode", "listen", "cycle_ms", "late_after_ms",
        "max_step_mm", "max_step_deg", "max_correction_mm", "max_correction_deg",
        "accel_mps2", "settle_mm", "settle_deg", "settle_cycles", "settle_timeout_s",
        "silence_ms", "flange_frame", "user", "priority",
    )  # fmt: skip
    table = DriverTable(path, "rsi", known)
    file, number = table.file, table.number
    ethernet = table.path("ethernet")
    assert ethernet is not None
    config = load_rsi_config(
        ethernet, table.path("context", False), table.path("program", False), table.get("mode")
    )
    cycle_ms = number("cycle_ms", 4.0)
    if cycle_ms not in (4.0, 12.0):
        raise RsiConfigError(f"{table.where('cycle_ms')} must be 4 or 12 (RSI's IPO cycles)")
    frame = table.get("flange_frame", [0.0] * 6)
    if not (isinstance(frame, list) and len(frame) == 6):
        raise RsiConfigError(f"{table.where('flange_frame')} must be [X, Y, Z, A, B, C] (mm, °)")
    user = table.get("user", {})
    if not isinstance(user, dict):
        raise RsiConfigError(f"{file}: [rsi.user] must be a table of element = value")
    names = {
        e.element if e.attribute is None else f"{e.element}.{e.attribute}"
        for e in config.user_receive
    }
    for key in user:
        if key not in names:
            raise RsiConfigError(
                f"{file}: [rsi.user] {key!r} is not a user element of "
                f"{config.ethernet_file.name}'s <RECEIVE> ({', '.join(sorted(names)) or 'none'})"
            )
    step_mm = number("max_step_mm", 0.8)
    step_deg = number("max_step_deg", 0.1)
    if config.mode == "relative":  # the LIMIT objects bound each increment
        limit = min(config.step_limit("RKorr", a) for a in "XYZ")
        step_mm = min(step_mm, _MARGIN * limit)
        limit = min(config.step_limit("RKorr", a) for a in "ABC")
        step_deg = min(step_deg, _MARGIN * limit)
    cycle_s = cycle_ms * 1e-3
    return RsiSettings(
        config=config,
        listen=str(table.get("listen", config.ip)),
        cycle_s=cycle_s,
        late_after_s=number("late_after_ms", cycle_ms / 2) * 1e-3,
        step_mm=step_mm,
        step_deg=step_deg,
        correction_mm=number("max_correction_mm", 5.0),
        correction_deg=number("max_correction_deg", 0.5),
        accel_mps2=number("accel_mps2", 0.5),
        settle=Settle(
            m=number("settle_mm", 0.02) * 1e-3,
            rad=number("settle_deg", 0.01) * _DEG,
            cycles=int(number("settle_cycles", 10)),
            timeout_s=number("settle_timeout_s", 3.0),
        ),
        # the robot gives up after Timeout late cycles in a row: silence beyond that is lost
        silence_s=number("silence_ms", max(200.0, (config.timeout_packets or 0) * cycle_ms)) * 1e-3,
        T_rist_flange=_frame(tuple(float(v) for v in frame)),
        user={str(k): float(v) for k, v in user.items()},
        priority=int(number("priority", 0, low=-1)),
        source=file,
    )


@dataclass
class _Rob:
    ipoc: int
    rist: tuple[float, ...] | None
    rsol: tuple[float, ...] | None
    aipos: tuple[float, ...] | None
    aspos: tuple[float, ...] | None
    delay: int | None


_PARSER = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)


def _values(node: Any, names: tuple[str, ...]) -> tuple[float, ...]:
    out = tuple(float(node.get(n)) for n in names)
    if not all(math.isfinite(v) for v in out):
        raise ValueError("not finite")
    return out


class RsiDriver(StreamingDriver):
    """The `RealtimeRobotDriver` of a KUKA KR C4 over RSI Ethernet (see the module doc)."""

    protocol = "RSI"

    def __init__(self, device: str, arm: SerialArm, settings: RsiSettings) -> None:
        self.settings = settings
        step_m = settings.step_mm * 1e-3
        limits = Limits(
            step_m=step_m,
            step_rad=settings.step_deg * _DEG,
            correction_m=settings.correction_mm * 1e-3,
            correction_rad=settings.correction_deg * _DEG,
        )
        super().__init__(
            device, arm, settings.cycle_s, limits, settings.settle,
            settings.late_after_s, settings.silence_s,
        )  # fmt: skip
        config = settings.config
        self.config = config
        self._flange = settings.T_rist_flange
        self._flange_inv = np.linalg.inv(settings.T_rist_flange)
        self._cartesian = config.cartesian
        self._precision = config.precision
        self._socket: socket.socket | None = None
        self._start_rist: NDArray[np.float64] | None = None  # RSol at RSI's start
        self._start_q_deg: NDArray[np.float64] | None = None  # ASPos at RSI's start
        self._sent = np.zeros(6)  # the totals the robot has been sent (rounded)
        # every increment the robot may still count late: it stops after Timeout in a row, so
        # a stall of more than 16 cycles (64 ms) no longer loses what it dropped for good
        self._recent: deque[tuple[int, NDArray[np.float64]]] = deque(
            maxlen=max(16, (config.timeout_packets or 100) + 2)
        )
        self._delay: int | None = None
        self._last_ipoc: int | None = None
        self._ipoc_step: int | None = None
        self._ending = False
        self._user = dict(settings.user)
        self._template = self._answer_template()
        # each increment's bound (relative mode): the driver's step within the LIMIT objects
        if self._cartesian:
            self._step_bounds = np.array([settings.step_mm] * 3 + [settings.step_deg] * 3)
        else:
            self._step_bounds = np.full(6, settings.step_deg)
        self.peer: tuple[str, int] | None = None

    @classmethod
    def from_context(cls, context: Any) -> RsiDriver:
        from cell.robots import robot_model

        if context.config is None:
            raise RsiConfigError("the rsi driver needs --driver-config rsi.toml (docs/drivers.md)")
        return cls(
            str(context.device), robot_model(context.cell.robot), load_rsi_settings(context.config)
        )

    # -- the wire ----------------------------------------------------------------------------------
    def _answer_template(self) -> str:
        """The ``<Sen>`` with one ``{}`` per value, in RECEIVE order, and one for the IPOC."""
        groups: dict[str, list[tuple[str | None, str]]] = {}
        for e in self.config.receive:
            groups.setdefault(e.element, []).append((e.attribute, e.type))
        self._order: list[str] = []
        parts = [f'<Sen Type="{self.config.sentype}">']
        for element, members in groups.items():
            if members[0][0] is None:  # a value in the element's text
                parts.append(f"<{element}>{{}}</{element}>")
                self._order.append(element)
                continue
            attributes = " ".join(f'{attribute}="{{}}"' for attribute, _ in members)
            parts.append(f"<{element} {attributes} />")
            self._order.extend(f"{element}.{attribute}" for attribute, _ in members)
        parts.append("<IPOC>{}</IPOC></Sen>")
        return "".join(parts)

    def encode(self, values: dict[str, float], ipoc: int) -> bytes:
        """The answer for ``values`` (RKorr.X …, AK.A1 …, user elements) and ``ipoc``."""
        precision = self._precision
        texts = []
        types = {
            (e.element if e.attribute is None else f"{e.element}.{e.attribute}"): e.type
            for e in self.config.receive
        }
        for name in self._order:
            value = values.get(name, self._user.get(name, 0.0))
            kind = types[name]
            if kind == "DOUBLE":
                texts.append(f"{value:.{precision}f}")
            elif kind == "BOOL":
                texts.append("1" if value else "0")
            else:
                texts.append(str(int(value)))
        return self._template.format(*texts, ipoc).encode("ascii")

    def parse(self, data: bytes) -> _Rob:
        """A ``<Rob>`` message; `ValueError` if it is not one with the configured elements."""
        try:
            root = etree.fromstring(data, _PARSER)
        except etree.XMLSyntaxError as exc:
            raise ValueError(f"not XML: {exc}") from None
        if root.tag != "Rob":
            raise ValueError(f"<{etree.QName(root).localname}>, not <Rob>")
        config = self.config

        def get(element: str, names: tuple[str, ...]) -> tuple[float, ...] | None:
            if not config.sends(element):
                return None
            node = root.find(element)
            if node is None:
                raise ValueError(f"no <{element}> though the SEND configuration lists it")
            try:
                return _values(node, names)
            except (TypeError, ValueError):
                raise ValueError(f"<{element}> lacks or garbles {' '.join(names)}") from None

        ipoc_node = root.find("IPOC")
        if ipoc_node is None or not (ipoc_node.text or "").strip().isdigit():
            raise ValueError("no <IPOC> number")
        delay = None
        if config.sends("Delay"):
            node = root.find("Delay")
            text = node.get("D") if node is not None else None
            if text is None or not text.strip().lstrip("-").isdigit():
                raise ValueError("no <Delay D=...> though the SEND configuration lists it")
            delay = int(text)
        return _Rob(
            ipoc=int((ipoc_node.text or "").strip()),
            rist=get("RIst", CORRECTION_AXES),
            rsol=get("RSol", CORRECTION_AXES),
            aipos=get("AIPos", JOINT_AXES),
            aspos=get("ASPos", JOINT_AXES),
            delay=delay,
        )

    def _warm_up_protocol(self, T: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        frame = dict(zip(CORRECTION_AXES, (*(T[:3, 3] * 1e3), *matrix_abc(T[:3, :3])), strict=True))
        axes = dict(zip(JOINT_AXES, np.degrees(q), strict=True))
        parts = ['<Rob TYPE="KUKA">']
        for element, values in (("RIst", frame), ("RSol", frame), ("AIPos", axes), ("ASPos", axes)):
            attributes = " ".join(f'{k}="{v:.4f}"' for k, v in values.items())
            parts.append(f"<{element} {attributes}/>")
        parts.append('<Delay D="0"/><IPOC>0</IPOC></Rob>')
        self.parse("".join(parts).encode())
        self.encode({}, 0)
        matrix_abc(abc_matrix(1.0, 2.0, 3.0))

    # -- the socket --------------------------------------------------------------------------------
    def _bind(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.settings.listen, self.config.port))
        except OSError as exc:
            sock.close()
            raise RsiConfigError(
                f"cannot listen on {self.settings.listen}:{self.config.port} for RSI "
                f"({self.config.ethernet_file.name} IP_NUMBER/PORT): {exc}"
            ) from None
        sock.setblocking(False)
        self._socket = sock

    def _unbind(self) -> None:
        if self._socket is not None:
            self._socket.close()

    @property
    def address(self) -> tuple[str, int]:
        """Where the driver listens (the port is the Ethernet configuration's)."""
        assert self._socket is not None
        host, port = self._socket.getsockname()[:2]
        return str(host), int(port)

    def _finish(self) -> None:
        """Send the user element ``Stop`` = 1 for a few cycles, if the answer carries one."""
        if "Stop" in self._order and self._last is not None and not self._stopping.is_set():
            self._ending = True
            deadline = time.monotonic() + 10 * self._cycle_s
            while time.monotonic() < deadline and self._thread is not None:
                time.sleep(self._cycle_s)

    def run_socket(self) -> None:
        sock = self._socket
        assert sock is not None
        why = raise_priority(self.settings.priority)
        if why is not None:
            self._on_event("warning", f"RSI: {why}")
        connected = False
        while not self._stopping.is_set():
            ready, _, _ = select.select([sock], [], [], 0.05)
            now = time.monotonic()
            if not ready:
                if connected and now - self._last_arrival > self.silence_s:
                    connected = False
                    self._reset(f"no <Rob> from the robot for {self.silence_s * 1e3:.0f} ms")
                continue
            found = self._newest(sock)
            if found is None:
                continue
            rob, peer, arrived = found
            if connected and self._last_ipoc is not None and rob.ipoc <= self._last_ipoc:
                self._reset("the robot restarted RSI (its IPOC went back)")
            connected = True
            self.peer = peer
            try:
                cycle, values = self._answer(rob, arrived)
                sock.sendto(self.encode(values, rob.ipoc), peer)
            except OSError as exc:
                self.stats.missing += 1
                self._on_event("warning", f"RSI: the answer to IPOC {rob.ipoc} failed: {exc}")
                continue
            self.stats.answer(time.monotonic() - arrived, self.late_after_s)
            self.after_cycle(cycle)

    def _newest(self, sock: socket.socket) -> tuple[_Rob, tuple[str, int], float] | None:
        """The newest ``<Rob>`` waiting (older ones were overtaken: unanswered, missing);
        undecodable datagrams are dropped and counted."""
        newest = None
        while True:
            try:
                data, peer = sock.recvfrom(65536)
            except BlockingIOError:
                return newest
            arrived = time.monotonic()
            try:
                rob = self.parse(data)
            except ValueError as exc:
                stats = self.stats
                stats.garbage += 1
                if stats.garbage in (1, 10, 100, 1000) or stats.garbage % 10000 == 0:
                    self._on_event(
                        "warning", f"RSI: dropped an undecodable datagram from {peer}: {exc}"
                    )
                continue
            if newest is not None:  # overtaken: unanswered, so late by the robot's count too
                self.stats.missing += 1
                self._recent.append((newest[0].ipoc, np.zeros(6)))
                if self._last_ipoc is not None:
                    self._last_ipoc = newest[0].ipoc  # not a cycle the robot skipped
            newest = rob, peer, arrived

    def _reset(self, why: str) -> None:
        self._start_rist = None
        self._start_q_deg = None
        self._sent = np.zeros(6)
        self._recent.clear()
        self._delay = None
        self._last_ipoc = None
        self.connection_lost(why)

    # -- one cycle ---------------------------------------------------------------------------------
    def _answer(self, rob: _Rob, arrived: float) -> tuple[RobotCycle, dict[str, float]]:
        stats = self.stats
        stats.cycles += 1
        if self._last_ipoc is not None:
            step = rob.ipoc - self._last_ipoc
            if self._ipoc_step is None or 0 < step < self._ipoc_step:
                self._ipoc_step = step
            elif step > self._ipoc_step:
                stats.robot_skipped += step // self._ipoc_step - 1
        self._last_ipoc = rob.ipoc
        if rob.delay is not None:
            if self._delay is not None and rob.delay > self._delay:
                self._dropped(rob.delay - self._delay)
            self._delay = rob.delay
            stats.controller_late = rob.delay
        arm = self.arm
        q_deg = np.array(rob.aipos) if rob.aipos is not None else None
        qs_deg = np.array(rob.aspos) if rob.aspos is not None else None
        if rob.rist is not None:
            T = _frame(rob.rist) @ self._flange
        else:
            assert q_deg is not None
            T = arm.forward_matrix(q_deg * _DEG)
        if rob.rsol is not None:
            T_rist_plan = _frame(rob.rsol)
        elif qs_deg is not None:
            T_rist_plan = arm.forward_matrix(qs_deg * _DEG) @ self._flange_inv
        else:
            T_rist_plan = T @ self._flange_inv
        T_plan = T_rist_plan @ self._flange
        if self._start_rist is None:  # RSI has just started: no correction yet
            self._start_rist = T_rist_plan
            self._start_q_deg = qs_deg if qs_deg is not None else q_deg
            self._sent = np.zeros(6)
            self._check_model(T, q_deg)
        assert q_deg is not None  # the configuration check makes DEF_AIPos required
        joints = q_deg * _DEG
        stream = self._stream
        cycle = RobotCycle(
            index=rob.ipoc,
            t_s=arrived,
            T_base_flange=T,
            T_base_flange_planned=T_plan,
            joints_rad=tuple(float(v) for v in joints),  # type: ignore[arg-type]
            joints_planned_rad=(
                tuple(float(v) for v in qs_deg * _DEG) if qs_deg is not None else None  # type: ignore[arg-type]
            ),
            moving=stream is not None and stream.moving,
        )
        T_des = self.answer_cycle(cycle, self._start_rist @ self._flange)
        total = self._total(T_des @ self._flange_inv, cycle)
        values = self._correction_values(total)
        if self._ending:
            values["Stop"] = 1.0
        return cycle, values

    def _dropped(self, count: int) -> None:
        """The robot counted ``count`` more late cycles: in relative mode it dropped their
        increments, so take them back from what it was sent (they go out again). The late
        ones are the latest: a cycle is judged when the next begins, and one the driver
        skipped (recorded with a zero increment) is always late."""
        if self.config.mode != "relative":
            return
        for _ in range(min(count, len(self._recent))):
            _, increment = self._recent.pop()
            self._sent = self._sent - increment

    def _total(self, T_rist: NDArray[np.float64], cycle: RobotCycle) -> NDArray[np.float64]:
        """The correction totals (X Y Z mm, A B C °, or A1-A6 °) that put the TCP at T_rist."""
        start = self._start_rist
        assert start is not None
        if self._cartesian:
            p = (T_rist[:3, 3] - start[:3, 3]) * 1e3
            a, b, c = matrix_abc(T_rist[:3, :3] @ start[:3, :3].T)
            return self._clamp(np.array([p[0], p[1], p[2], a, b, c]))
        assert self._start_q_deg is not None
        T = T_rist @ self._flange
        near = np.asarray(cycle.joints_planned_rad or cycle.joints_rad)
        q = self.arm.inverse_near(T, self.arm.configuration(near), near)
        if q is None:
            return self._sent.copy()  # out of reach: hold
        total = q / _DEG - self._start_q_deg
        config = self.config
        lower = np.maximum(np.array(config.axis_lower_deg), -np.array(config.axis_mon_deg))
        upper = np.minimum(np.array(config.axis_upper_deg), np.array(config.axis_mon_deg))
        return np.clip(total, _MARGIN * lower, _MARGIN * upper)

    def _clamp(self, total: NDArray[np.float64]) -> NDArray[np.float64]:
        """Keep a Cartesian total within POSCORR's box and angle and POSCORRMON's norms."""
        config = self.config
        p = np.clip(
            total[:3], _MARGIN * np.array(config.lower_mm), _MARGIN * np.array(config.upper_mm)
        )
        norm = float(np.linalg.norm(p))
        if norm > _MARGIN * config.mon_trans_mm:
            p = p * (_MARGIN * config.mon_trans_mm / norm)
        R = abc_matrix(*total[3:])
        angle = math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))))
        limit = _MARGIN * min(config.max_rot_deg, config.mon_rot_deg)
        abc = total[3:]
        if angle > limit:
            from devices.robot.setpoints import rotation_vector, rotvec_matrix

            rv = rotation_vector(R) * (limit / angle)
            abc = np.array(matrix_abc(rotvec_matrix(rv)))
        if angle > limit or not np.array_equal(p, total[:3]):
            self._stream_clamped()
        return np.concatenate([p, abc])

    def _stream_clamped(self) -> None:
        stream = self._stream
        if stream is not None:
            stream.clamped_corrections += 1

    def _correction_values(self, total: NDArray[np.float64]) -> dict[str, float]:
        names = (
            [f"RKorr.{a}" for a in CORRECTION_AXES]
            if self._cartesian
            else [f"AK.{a}" for a in JOINT_AXES]
        )
        scale = 10.0**self._precision
        if self.config.mode == "absolute":
            values = np.round(total * scale) / scale
            self._sent = values
        else:
            # unwrap A, B, C so that an increment never jumps by a turn
            if self._cartesian:
                total = total.copy()
                total[3:] = self._sent[3:] + (total[3:] - self._sent[3:] + 180.0) % 360.0 - 180.0
            step = np.clip(total - self._sent, -self._step_bounds, self._step_bounds)
            values = np.round(step * scale) / scale
            self._sent = self._sent + values
            self._recent.append((self._last_ipoc or 0, values))
        return dict(zip(names, values.tolist(), strict=True))

    def _check_model(self, T: NDArray[np.float64], q_deg: NDArray[np.float64] | None) -> None:
        """At RSI's start: does the cell's robot model put the flange where RIst says?"""
        if q_deg is None:
            return
        T_model = self.arm.forward_matrix(q_deg * _DEG)
        off = float(np.linalg.norm(T_model[:3, 3] - T[:3, 3]))
        R = T_model[:3, :3].T @ T[:3, :3]
        angle = math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))))
        if off > 1e-3 or angle > 0.1:
            self._on_event(
                "warning",
                f"RSI: the robot model {self.arm.name} puts the flange {off * 1e3:.1f} mm / "
                f"{angle:.2f}° from where RIst reports it (A1-A6 = "
                f"{np.round(q_deg, 2).tolist()}): check the cell's [robot] model and the "
                "driver's flange_frame (docs/drivers.md)",
            )

    # -- motion checks -----------------------------------------------------------------------------
    def _check_total(self, motion: Motion) -> None:
        """Refuse a target outside the RSI correction range around RSI's start pose."""
        start = self._start_rist
        if start is None or not self._cartesian:
            return
        margin = self.limits.correction_m * 1e3  # leave the real-time loop its share
        config = self.config
        for s in np.linspace(0.0, 1.0, 9):
            T = motion.pose_at(float(s), self.arm) @ self._flange_inv
            p = (T[:3, 3] - start[:3, 3]) * 1e3
            for i, axis in enumerate("XYZ"):
                if not (config.lower_mm[i] + margin <= p[i] <= config.upper_mm[i] - margin):
                    raise UnreachableError(
                        f"the path leaves RSI's correction range: {p[i]:.1f} mm along {axis} "
                        f"from RSI's start pose, POSCORR allows [{config.lower_mm[i]:g}, "
                        f"{config.upper_mm[i]:g}] mm less the real-time loop's {margin:g} mm "
                        f"({config.context_file.name if config.context_file else 'the context'})"
                    )
            if float(np.linalg.norm(p)) > config.mon_trans_mm - margin:
                raise UnreachableError(
                    f"the path goes {np.linalg.norm(p):.1f} mm from RSI's start pose, beyond "
                    f"POSCORRMON MaxTrans {config.mon_trans_mm:g} mm less {margin:g} mm"
                )
            R = T[:3, :3] @ start[:3, :3].T
            angle = math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))))
            limit = min(config.max_rot_deg, config.mon_rot_deg) - self.settings.correction_deg
            if angle > limit:
                raise UnreachableError(
                    f"the path turns the tool {angle:.1f}° from RSI's start pose, beyond the "
                    f"{limit:g}° POSCORR/POSCORRMON allow less the real-time loop's share"
                )
