"""The ABB EGM driver: the robot's ``EgmRobot`` every 4 ms, the driver's ``EgmSensor`` back.

The IRC5 / OmniCore runs the shipped RAPID module (``devices/robot/abb/CellEgm.mod``):
``EGMSetupUC`` on the UDP device of the shipped configuration, then ``EGMActPose`` (tool0,
wobj0, base frames) and ``EGMRunPose`` in a loop, the position guidance in which the
robot follows the sensor's planned pose. Every cycle (``\\SampleRate``, 4 ms) it sends
``EgmRobot`` (header seqno / tm / mtype DATA; feedback joints in ° and the flange pose in
mm with a scalar-first quaternion; planned; motor, MCI and RAPID execution state;
``mciConvergenceMet``); the driver answers ``EgmSensor`` (mtype CORRECTION) with the
planned flange pose, its header's seqno that of the message it answers.

In ``mode = "path"`` the RAPID program moves the robot itself (``EGMActMove`` and
``EGMMoveL``), and the driver sends only the real-time loop's correction as
``EgmSensorPathCorr`` (position in path coordinates: x along the motion, z the tool's
z made normal to it, y completing them; check on commissioning).

EGM's own guards are kept: the driver answers every message (a sensor silent for
``\\CommTimeout`` stops EGM with an error); its paths keep every axis below the RAPID
program's ``\\MaxSpeedDeviation``; a fine point is reached when the robot is within the
convergence tolerance of ``EGMActPose``. When the bus goes quiet (no controller left,
the agent closing) the motion ramps down and the driver holds the pose until the robot
reports convergence, so ``EGMRunPose`` ends on its ``\\CondTime`` and not on a timeout.
"""

from __future__ import annotations

import math
import select
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from google.protobuf.message import DecodeError
from numpy.typing import NDArray

from cell.kinematics import SerialArm
from devices.robot import egm_pb2 as pb
from devices.robot.driver import RobotCycle
from devices.robot.driver_config import DriverConfigError, DriverTable, raise_priority
from devices.robot.setpoints import Limits, SetpointStream
from devices.robot.streaming import Settle, StreamingDriver

__all__ = [
    "EgmDriver",
    "EgmSettings",
    "load_egm_settings",
    "matrix_quaternion",
    "quaternion_matrix",
]

SHIPPED = Path(__file__).resolve().parent / "abb"
"""The shipped robot-side files: RAPID module, EGM and UDP device configuration."""

_DEG = math.pi / 180.0
_DATA = pb.EgmHeader.MSGTYPE_DATA
_RUNNING = pb.EgmMCIState.MCI_RUNNING


def quaternion_matrix(u0: float, u1: float, u2: float, u3: float) -> NDArray[np.float64]:
    """The rotation matrix of a scalar-first quaternion (normalised here)."""
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2 + u3 * u3)
    if not n > 1e-9:
        raise ValueError("a zero quaternion")
    w, x, y, z = u0 / n, u1 / n, u2 / n, u3 / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quaternion(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The scalar-first unit quaternion (u0 ≥ 0) of a rotation matrix (Shepperd)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


@dataclass(frozen=True)
class EgmSettings:
    """The driver's configuration; the guards must equal the RAPID program's (docs/drivers.md)."""

    listen: str
    port: int
    mode: Literal["pose", "path"]
    cycle_s: float
    late_after_s: float
    comm_timeout_s: float  # EGMSetupUC \CommTimeout
    max_speed_deviation_deg_s: float  # EGMActPose \MaxSpeedDeviation
    settle: Settle  # EGMActPose's convergence tolerance (\x … \rz), EGMRunPose \CondTime
    step_mm: float
    step_deg: float
    correction_mm: float
    correction_deg: float
    accel_mps2: float
    close_timeout_s: float
    priority: int = 0
    source: Path | None = None


def load_egm_settings(path: str | Path) -> EgmSettings:
    """Read the driver's TOML (its ``[egm]`` table)."""
    known = (
        "listen", "port", "mode", "cycle_ms", "late_after_ms", "comm_timeout_s",
        "max_speed_deviation_deg_s", "convergence_mm", "convergence_deg", "convergence_cycles",
        "settle_timeout_s", "max_step_mm", "max_step_deg", "max_correction_mm",
        "max_correction_deg", "accel_mps2", "close_timeout_s", "priority",
    )  # fmt: skip
    table = DriverTable(path, "egm", known)
    number = table.number
    port = int(number("port", 6510))
    if port >= 65536:
        raise DriverConfigError(f"{table.where('port')} must be a UDP port, got {port}")
    cycle_ms = number("cycle_ms", 4.0)
    return EgmSettings(
        listen=table.text("listen", "0.0.0.0"),
        port=port,
        mode=table.text("mode", "pose", ("pose", "path")),  # type: ignore[arg-type]
        cycle_s=cycle_ms * 1e-3,
        late_after_s=number("late_after_ms", cycle_ms / 2) * 1e-3,
        comm_timeout_s=number("comm_timeout_s", 1.0),
        max_speed_deviation_deg_s=number("max_speed_deviation_deg_s", 20.0),
        settle=Settle(
            m=number("convergence_mm", 0.02) * 1e-3,
            rad=number("convergence_deg", 0.01) * _DEG,
            cycles=int(number("convergence_cycles", 10)),
            timeout_s=number("settle_timeout_s", 3.0),
        ),
        step_mm=number("max_step_mm", 0.8),
        step_deg=number("max_step_deg", 0.1),
        correction_mm=number("max_correction_mm", 5.0),
        correction_deg=number("max_correction_deg", 0.5),
        accel_mps2=number("accel_mps2", 0.5),
        close_timeout_s=number("close_timeout_s", 3.0),
        priority=int(number("priority", 0, low=-1)),
        source=table.file,
    )


@dataclass
class _Robot:
    seqno: int
    tm: int
    T: NDArray[np.float64]
    T_planned: NDArray[np.float64] | None
    joints_deg: tuple[float, ...]
    planned_deg: tuple[float, ...] | None
    motors_on: bool | None
    mci_running: bool | None
    converged: bool | None
    rapid_running: bool | None


def _pose(pose: Any, what: str) -> NDArray[np.float64]:
    if not (pose.HasField("pos") and pose.HasField("orient")):
        raise ValueError(f"{what} lacks its position or quaternion")
    p, q = pose.pos, pose.orient
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(q.u0, q.u1, q.u2, q.u3)
    T[:3, 3] = (p.x * 1e-3, p.y * 1e-3, p.z * 1e-3)
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{what} is not finite")
    return T


def decode_robot(data: bytes) -> _Robot:
    """An ``EgmRobot``; `ValueError` if it is not one the driver can use."""
    try:
        message = pb.EgmRobot.FromString(data)
    except DecodeError as exc:
        raise ValueError(f"not an EgmRobot: {exc}") from None
    header = message.header
    if not message.HasField("header") or header.mtype != _DATA:
        raise ValueError("not a robot's data message (header.mtype is not MSGTYPE_DATA)")
    feedback = message.feedBack
    joints = tuple(feedback.joints.joints)
    if len(joints) < 6 or not all(math.isfinite(v) for v in joints):
        raise ValueError(f"feedBack.joints has {len(joints)} values, not 6 finite ones")
    planned = message.planned
    planned_joints = tuple(planned.joints.joints)
    return _Robot(
        seqno=header.seqno,
        tm=header.tm,
        T=_pose(feedback.cartesian, "feedBack.cartesian"),
        T_planned=_pose(planned.cartesian, "planned.cartesian")
        if planned.HasField("cartesian")
        else None,
        joints_deg=joints[:6],
        planned_deg=planned_joints[:6] if len(planned_joints) >= 6 else None,
        motors_on=message.motorState.state == pb.EgmMotorState.MOTORS_ON
        if message.HasField("motorState")
        else None,
        mci_running=message.mciState.state == _RUNNING if message.HasField("mciState") else None,
        converged=message.mciConvergenceMet if message.HasField("mciConvergenceMet") else None,
        rapid_running=message.rapidExecState.state == pb.EgmRapidCtrlExecState.RAPID_RUNNING
        if message.HasField("rapidExecState")
        else None,
    )


def encode_pose(seqno: int, T: NDArray[np.float64]) -> bytes:
    """``EgmSensor``: the planned flange pose (mm, scalar-first quaternion)."""
    message = pb.EgmSensor()
    header = message.header
    header.seqno = seqno
    header.mtype = pb.EgmHeader.MSGTYPE_CORRECTION
    cartesian = message.planned.cartesian
    p = T[:3, 3] * 1e3
    cartesian.pos.x, cartesian.pos.y, cartesian.pos.z = float(p[0]), float(p[1]), float(p[2])
    q = matrix_quaternion(T[:3, :3])
    o = cartesian.orient
    o.u0, o.u1, o.u2, o.u3 = q
    return message.SerializeToString()


def encode_path_correction(seqno: int, offset_mm: NDArray[np.float64], age_ms: int) -> bytes:
    """``EgmSensorPathCorr``: a position correction in path coordinates (mm)."""
    message = pb.EgmSensorPathCorr()
    message.header.seqno = seqno
    message.header.mtype = pb.EgmHeader.MSGTYPE_PATH_CORRECTION
    corr = message.pathCorr
    corr.pos.x, corr.pos.y, corr.pos.z = (float(v) for v in offset_mm)
    corr.age = max(int(age_ms), 0)
    return message.SerializeToString()


class EgmDriver(StreamingDriver):
    """The `RealtimeRobotDriver` of an ABB controller over EGM (see the module doc)."""

    protocol = "EGM"

    def __init__(self, device: str, arm: SerialArm, settings: EgmSettings) -> None:
        self.settings = settings
        limits = Limits(
            step_m=settings.step_mm * 1e-3,
            step_rad=settings.step_deg * _DEG,
            correction_m=settings.correction_mm * 1e-3,
            correction_rad=settings.correction_deg * _DEG,
        )
        silence = settings.comm_timeout_s  # the robot itself stops EGM after as long
        super().__init__(
            device, arm, settings.cycle_s, limits, settings.settle, settings.late_after_s, silence
        )
        self._socket: socket.socket | None = None
        self._last_seqno: int | None = None
        self._robot: _Robot | None = None
        self._previous_planned: NDArray[np.float64] | None = None
        self.peer: tuple[str, int] | None = None

    @classmethod
    def from_context(cls, context: Any) -> EgmDriver:
        from cell.robots import robot_model

        if context.config is None:
            raise DriverConfigError(
                "the egm driver needs --driver-config egm.toml (docs/drivers.md)"
            )
        return cls(
            str(context.device), robot_model(context.cell.robot), load_egm_settings(context.config)
        )

    def _warm_up_protocol(self, T: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        answer = encode_pose(0, T)
        message = pb.EgmRobot()
        message.header.mtype = _DATA
        for part in (message.feedBack, message.planned):
            part.joints.joints.extend(np.degrees(q).tolist())
            part.cartesian.CopyFrom(pb.EgmSensor.FromString(answer).planned.cartesian)
        decode_robot(message.SerializeToString())
        encode_path_correction(0, np.zeros(3), 0)

    # -- the socket --------------------------------------------------------------------------
    def _bind(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.settings.listen, self.settings.port))
        except OSError as exc:
            sock.close()
            raise DriverConfigError(
                f"cannot listen on {self.settings.listen}:{self.settings.port} for EGM "
                f"({self.settings.source}): {exc}"
            ) from None
        sock.setblocking(False)
        self._socket = sock

    def _unbind(self) -> None:
        if self._socket is not None:
            self._socket.close()

    @property
    def address(self) -> tuple[str, int]:
        assert self._socket is not None
        host, port = self._socket.getsockname()[:2]
        return str(host), int(port)

    def _finish(self) -> None:
        """Hold the pose until the robot's EGM motion has converged (EGMRunPose ends)."""
        if self._robot is None or self.settings.mode != "pose":
            return
        deadline = time.monotonic() + self.settings.close_timeout_s
        while time.monotonic() < deadline:
            robot, stream = self._robot, self._stream
            ended = robot is not None and (robot.converged or robot.mci_running is False)
            if ended and (stream is None or not stream.moving):
                return
            time.sleep(self._cycle_s)

    def _refuse_motion(self) -> str | None:
        if self.settings.mode == "path":
            return (
                "in EGM path mode the RAPID program moves the robot (EGMMoveL); the driver "
                "only corrects its path"
            )
        return None

    def _new_stream(self, stream: SetpointStream) -> None:
        stream.max_joint_speed_rad_s = self.settings.max_speed_deviation_deg_s * _DEG

    def run_socket(self) -> None:
        sock = self._socket
        assert sock is not None
        why = raise_priority(self.settings.priority)
        if why is not None:
            self._on_event("warning", f"EGM: {why}")
        connected = False
        while not self._stopping.is_set():
            ready, _, _ = select.select([sock], [], [], 0.05)
            if not ready:
                if connected and time.monotonic() - self._last_arrival > self.silence_s:
                    connected = False
                    self._last_seqno = None
                    self.connection_lost(
                        f"no EgmRobot from the robot for {self.silence_s * 1e3:.0f} ms"
                    )
                continue
            found = self._newest(sock)
            if found is None:
                continue
            robot, peer, arrived = found
            connected = True
            self.peer = peer
            try:
                cycle, answer = self._answer(robot, arrived)
                sock.sendto(answer, peer)
            except OSError as exc:
                self.stats.missing += 1
                self._on_event("warning", f"EGM: the answer to seqno {robot.seqno} failed: {exc}")
                continue
            self.stats.answer(time.monotonic() - arrived, self.late_after_s)
            self.after_cycle(cycle)

    def _newest(self, sock: socket.socket) -> tuple[_Robot, tuple[str, int], float] | None:
        newest = None
        while True:
            try:
                data, peer = sock.recvfrom(65536)
            except BlockingIOError:
                return newest
            arrived = time.monotonic()
            try:
                robot = decode_robot(data)
            except ValueError as exc:
                stats = self.stats
                stats.garbage += 1
                if stats.garbage in (1, 10, 100, 1000) or stats.garbage % 10000 == 0:
                    self._on_event("warning", f"EGM: dropped a datagram from {peer}: {exc}")
                continue
            if newest is not None:  # overtaken: unanswered
                self.stats.missing += 1
                if self._last_seqno is not None:
                    self._last_seqno = newest[0].seqno  # not a message the robot skipped
            newest = robot, peer, arrived

    # -- one cycle -----------------------------------------------------------------------------
    def _answer(self, robot: _Robot, arrived: float) -> tuple[RobotCycle, bytes]:
        stats = self.stats
        stats.cycles += 1
        if self._last_seqno is not None:
            gap = (robot.seqno - self._last_seqno) & 0xFFFFFFFF
            if gap > 1 and gap < 1 << 31:
                stats.robot_skipped += gap - 1
        self._last_seqno = robot.seqno
        self._robot = robot
        joints = tuple(v * _DEG for v in robot.joints_deg)
        planned = tuple(v * _DEG for v in robot.planned_deg) if robot.planned_deg else None
        stream = self._stream
        cycle = RobotCycle(
            index=robot.seqno,
            t_s=arrived,
            T_base_flange=robot.T,
            T_base_flange_planned=robot.T_planned,
            joints_rad=joints,  # type: ignore[arg-type]
            joints_planned_rad=planned,  # type: ignore[arg-type]
            moving=stream is not None and stream.moving,
        )
        start = robot.T_planned if robot.T_planned is not None else robot.T
        T_des = self.answer_cycle(cycle, start)
        if self.settings.mode == "path":
            return cycle, self._path_correction(robot, T_des, start)
        return cycle, encode_pose(robot.seqno, T_des)

    def _path_correction(
        self, robot: _Robot, T_des: NDArray[np.float64], T_plan: NDArray[np.float64]
    ) -> bytes:
        """The correction (T_des's offset from the planned pose) in path coordinates."""
        stream = self._stream
        correction = stream.correction.translation_m if stream is not None else np.zeros(3)
        previous, self._previous_planned = self._previous_planned, T_plan
        x = T_plan[:3, 3] - previous[:3, 3] if previous is not None else np.zeros(3)
        z = T_plan[:3, 2]
        if float(np.linalg.norm(x)) < 1e-7:  # standing still: the tool's frame
            R = T_plan[:3, :3]
        else:
            x = x / np.linalg.norm(x)
            z = z - (z @ x) * x
            z = z / np.linalg.norm(z) if np.linalg.norm(z) > 1e-9 else np.cross(x, [0.0, 1.0, 0.0])
            R = np.column_stack([x, np.cross(z, x), z])
        offset = R.T @ correction * 1e3
        return encode_path_correction(robot.seqno, offset, 0)
