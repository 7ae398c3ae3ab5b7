"""The simulated PLC: an EtherCAT master running the cell's I/O and its interlocks.

Seed 004 sec. 3 puts the robot and the tracker behind a master PLC as EtherCAT slaves: a
tracker measurement module (STM32 + ET1100) and an EL6695 bridge to the robot controller.
Here the bus carries three slaves, in this order on the line:

* ``io``: a digital I/O terminal. Outputs: ``chuck_release``, ``spindle_on``, ``drill_feed``,
  ``unlock.<module>`` per module. Inputs: ``chuck_clamped``, ``pre_pressure``,
  ``depth_reached``, ``abort``, ``estop_ok``, ``docked.<module>``, ``locked.<module>``.
  Outputs are energise-to-act, so the safe value of every output is off: a de-energised
  chuck is spring-clamped, a de-energised module brake is locked, the drill stops. That is
  what lets the watchdog and the e-stop drop all outputs to 0 safely. ``estop_ok`` is the
  safety chain, active-low as wired: a broken wire reads as an e-stop.
* ``tracker``: the measurement slave; each measurement enters the process image with the
  slave's distributed-clock time of arrival, a sequence number and a status code.
* ``robot``: the EL6695 bridge; robot state words in, a command word out (bit 0: enable,
  the hard-wired stop that thesis 7.1.2 recommends over a RAP request, fail-safe: the robot
  stops when it drops).

The program scan runs every cycle before the exchange: e-stop and abort drop outputs, a
feed whose conditions are lost is stopped, and a working counter below the expected value
drops every output (the PLC cannot see the whole cell). `SimPlc.request_outputs` is the only
way to energise an output; it refuses with an `InterlockError` that says why.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from devices.sim.ethercat import EtherCATMaster, PdoMap, Slave, SlaveState
from devices.sim.tracker import TrackerReading, TrackerStatus

__all__ = [
    "TRACKER_STATUS_CODES",
    "InterlockError",
    "PlcEvent",
    "ProcessImage",
    "SimPlc",
]

TRACKER_STATUS_CODES: dict[TrackerStatus, int] = {
    status: code for code, status in enumerate(TrackerStatus)
}
"""The ``tracker.status`` byte: 0 ok, 1 no_target, 2 beam_broken, 3 out_of_angle, ..."""

ROBOT_MOVING, ROBOT_SETTLED = 0x0001, 0x0002  # robot.status bits
ROBOT_ENABLE = 0x0001  # robot.command bit: the robot may move while it is set

SPINDLE_SPINUP_S = 1.0  # assumption: a pneumatic spindle reaches speed in about 1 s


class InterlockError(RuntimeError):
    """An output request that an interlock refused; ``reason`` is for the operator."""

    def __init__(self, output: str, reason: str) -> None:
        super().__init__(f"{output}: {reason}")
        self.output = output
        self.reason = reason


@dataclass(frozen=True)
class PlcEvent:
    """Something the PLC did on its own (dropped an output, tripped, recovered)."""

    t_s: float
    message: str


@dataclass(frozen=True)
class ProcessImage:
    """A snapshot of the PLC for the bus and the operator.

    ``slaves`` gives each slave's state machine state by its AL name (INIT, PREOP, BOOT,
    SAFEOP, OP, as `cell.protocol.ProcessImage`); ``slave_status`` says it for the operator,
    with the error flag and AL status code (``SAFE-OP+ERR (0x001B ...)``, ``LOST``).
    ``inputs`` is the PLC's view of every slave's inputs after the last exchange (bits of the
    I/O terminal, words of the tracker and robot slaves); ``outputs`` the I/O outputs the
    program commands; ``applied`` what the terminal drives.
    """

    cycle: int
    t_s: float
    dc_time_ns: int
    slaves: dict[str, str]
    slave_status: dict[str, str]
    wkc: int
    expected_wkc: int
    inputs: dict[str, bool | int | float]
    outputs: dict[str, bool]
    applied: dict[str, bool]
    estop: bool
    estop_reason: str
    faults: tuple[str, ...] = field(default=())


def _io_maps(modules: Sequence[str]) -> tuple[PdoMap, PdoMap]:
    inputs = PdoMap(
        [
            ("chuck_clamped", "bool"),
            ("pre_pressure", "bool"),
            ("depth_reached", "bool"),
            ("abort", "bool"),
            ("estop_ok", "bool"),
            *[(f"docked.{m}", "bool") for m in modules],
            *[(f"locked.{m}", "bool") for m in modules],
        ]
    )
    outputs = PdoMap(
        [
            ("chuck_release", "bool"),
            ("spindle_on", "bool"),
            ("drill_feed", "bool"),
            *[(f"unlock.{m}", "bool") for m in modules],
        ]
    )
    return inputs, outputs


def _tracker_maps() -> tuple[PdoMap, PdoMap]:
    inputs = PdoMap(
        [
            ("tracker.status", "u8"),
            ("tracker.seq", "u16"),
            ("tracker.dc_time_ns", "u64"),
            *[(f"tracker.{axis}_m", "f64") for axis in "xyz"],
            *[(f"tracker.q{i}", "f64") for i in range(4)],
        ]
    )
    return inputs, PdoMap([("tracker.measure", "bool")])


def _robot_maps() -> tuple[PdoMap, PdoMap]:
    inputs = PdoMap(
        [
            ("robot.status", "u16"),
            ("robot.seq", "u16"),
            *[(f"robot.j{i}_udeg", "i32") for i in range(1, 7)],  # joint angles, µdeg
        ]
    )
    return inputs, PdoMap([("robot.command", "u16")])


class SimPlc:
    """The cell's PLC, stepped in simulated time at its EtherCAT cycle.

    The world is its plant: it sets sensor inputs (`set_input`), feeds tracker readings
    and robot state into the slaves, and reads what the outputs drive (`applied`). The
    controller's side is `request_outputs`, `estop`, `recover` and `process_image`.
    """

    def __init__(
        self,
        modules: Sequence[str],
        cycle_s: float = 0.001,
        seed: int = 0,
        *,
        watchdog_s: float = 0.1,
    ) -> None:
        modules = list(modules)
        if len(set(modules)) != len(modules):
            raise ValueError(f"module ids must be unique, got {modules}")
        self.modules = modules
        io_in, io_out = _io_maps(modules)
        tr_in, tr_out = _tracker_maps()
        rb_in, rb_out = _robot_maps()
        self._io = Slave("io", io_in, io_out, watchdog_s=watchdog_s)  # digital I/O terminal
        self._tracker = Slave("tracker", tr_in, tr_out, watchdog_s=watchdog_s)  # STM32 + ET1100
        self._robot = Slave("robot", rb_in, rb_out, watchdog_s=watchdog_s)  # EL6695 bridge
        self.master = EtherCATMaster([self._io, self._tracker, self._robot], cycle_s, seed)
        # In-place views of the master's logical images, one per slave.
        out_image, in_image = (
            memoryview(self.master.output_image),
            memoryview(self.master.input_image),
        )
        self._io_out = out_image[self.master.output_slice("io")]
        self._robot_out = out_image[self.master.output_slice("robot")]
        self._tracker_out = out_image[self.master.output_slice("tracker")]
        self._io_in = in_image[self.master.input_slice("io")]
        self._applied_raw = b""
        self._applied: dict[str, bool] = {}
        self._tracker_record = tr_in.record(tr_in.names)
        self._robot_record = rb_in.record(rb_in.names)
        self._cycle = 0
        self._pending_s = 0.0
        self._stall_until_s = -math.inf
        self._estop_command = False
        self._estop_reason = ""
        self._spindle_since_s: float | None = None
        self._tracker_seq = 0
        self._robot_seq = 0
        self._wkc_fault = False
        self.events: deque[PlcEvent] = deque(maxlen=1000)
        self._reset_tracker_image()
        io_in.write(self._io.input_image, "estop_ok", True)  # the safety chain is healthy
        for m in modules:
            io_in.write(self._io.input_image, f"locked.{m}", True)
        self.master.bring_up(0.0)
        self._tracker.outputs.write(self._tracker_out, "tracker.measure", True)

    # -- time ----------------------------------------------------------------------------
    @property
    def cycle_s(self) -> float:
        return self.master.cycle_s

    @property
    def t_s(self) -> float:
        return self._cycle * self.master.cycle_s

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` seconds: run every EtherCAT cycle that falls in it."""
        if dt_s < 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s must be finite and ≥ 0, got {dt_s!r}")
        self._pending_s += dt_s
        cycles = math.floor(self._pending_s / self.master.cycle_s + 1e-9)
        self._pending_s -= cycles * self.master.cycle_s
        for _ in range(cycles):
            self._cycle += 1
            t = self.t_s
            if t >= self._stall_until_s:
                self._scan(t)
                self.master.exchange(t)
                self._check_wkc(t)
            for slave in self.master.check_watchdogs(t):
                if slave is self._io:
                    self._clear_outputs()  # nothing comes back on by itself after recover()
                self._event(
                    t,
                    f"slave {slave.name!r} watchdog: no outputs for more than "
                    f"{slave.watchdog_s * 1e3:.0f} ms; outputs dropped to safe, "
                    f"{slave.status_text}",
                )

    def _scan(self, t: float) -> None:
        """The PLC program: interlocks that act on their own, every cycle."""
        io_out, sensor, view = self._io.outputs, self._io.inputs.read, self._io_in
        estop = self.estop_active
        abort = bool(sensor(view, "abort"))
        commanded = self._commanded
        if estop or self._wkc_fault:
            if any(commanded(name) for name in io_out.names):
                self._clear_outputs()
                why = f"e-stop ({self.estop_reason})" if estop else "EtherCAT working counter low"
                self._event(t, f"all outputs dropped: {why}")
        elif abort and (commanded("spindle_on") or commanded("drill_feed")):
            io_out.write(self._io_out, "drill_feed", False)
            io_out.write(self._io_out, "spindle_on", False)
            self._event(t, "abort input: drill feed and spindle stopped")
        if commanded("drill_feed"):
            if not commanded("spindle_on"):
                io_out.write(self._io_out, "drill_feed", False)
                self._event(t, "drill feed stopped: the spindle stopped")
            elif not sensor(view, "pre_pressure"):
                io_out.write(self._io_out, "drill_feed", False)
                self._event(t, "drill feed stopped: pre-pressure lost")
        if not commanded("spindle_on"):
            self._spindle_since_s = None
        elif self._spindle_since_s is None:
            self._spindle_since_s = t
        enable = 0 if (estop or abort) else ROBOT_ENABLE
        self._robot.outputs.write(self._robot_out, "robot.command", enable)

    def _check_wkc(self, t: float) -> None:
        wkc, expected = self.master.wkc, self.master.expected_wkc
        if wkc != expected and not self._wkc_fault:
            self._wkc_fault = True
            self._event(t, f"EtherCAT working counter {wkc} of {expected}: {self._bus_fault()}")
        elif wkc == expected and self._wkc_fault:
            self._wkc_fault = False
            self._event(t, f"EtherCAT working counter back to {expected}")

    # -- the controller's side --------------------------------------------------------------
    @property
    def output_names(self) -> list[str]:
        return self._io.outputs.names

    @property
    def input_names(self) -> list[str]:
        return self._io.inputs.names

    @property
    def estop_active(self) -> bool:
        chain_ok = self._io.inputs.read(self._io_in, "estop_ok")
        return self._estop_command or not chain_ok

    @property
    def estop_reason(self) -> str:
        if self._estop_command:
            return self._estop_reason
        return "" if not self.estop_active else "safety chain open (estop_ok input low)"

    def estop(self, active: bool, reason: str = "") -> None:
        """Latch or release the cell's e-stop. Active, it drops every output at once.

        Releasing it energises nothing: outputs must be requested again.
        """
        if active:
            self._estop_command = True
            self._estop_reason = reason or "e-stop"
            self._clear_outputs()
            self._event(self.t_s, f"e-stop: {self._estop_reason}; all outputs dropped")
        elif self._estop_command:
            self._estop_command, self._estop_reason = False, ""
            self._event(self.t_s, "e-stop released")

    def request_outputs(self, outputs: Mapping[str, bool]) -> None:
        """Command I/O outputs, all or none: raises `InterlockError` if any is refused.

        Switching an output off is always allowed; switching one on must pass the
        interlocks: no e-stop, the bus whole, the I/O terminal in OP, and
        drill feed only with the spindle up to speed and pre-pressure applied;
        a module unlock only with the chuck clamped on that module;
        a chuck release only while every docked module is locked.
        """
        known = set(self._io.outputs.names)
        for name, value in outputs.items():
            if name not in known:
                raise KeyError(
                    f"PLC has no output {name!r}; outputs: {', '.join(self._io.outputs.names)}"
                )
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"output {name!r} must be set to True or False, got {value!r}")
        for name, value in outputs.items():
            if value and not self._commanded(name):
                reason = self._refusal(name)
                if reason is not None:
                    raise InterlockError(name, reason)
        for name, value in outputs.items():
            self._io.outputs.write(self._io_out, name, bool(value))
        if outputs.get("spindle_on") and self._spindle_since_s is None:
            self._spindle_since_s = self.t_s

    def _refusal(self, name: str) -> str | None:
        if self.estop_active:
            return f"refused: the e-stop is active ({self.estop_reason}); release it first"
        if self._wkc_fault or not self.master.wkc_ok:
            return (
                f"refused: EtherCAT working counter {self.master.wkc} of "
                f"{self.master.expected_wkc} ({self._bus_fault()}); outputs stay safe until "
                "the bus is whole and recover() has run"
            )
        if self._io.state is not SlaveState.OP or self._io.error:
            return (
                f"refused: the I/O terminal is {self._io.status_text}, so outputs are held "
                "safe; call recover()"
            )
        view, sensor = self._io_in, self._io.inputs.read
        if name == "drill_feed":
            if not self._commanded("spindle_on"):
                return "refused: the spindle is off; switch spindle_on on first"
            running = self.t_s - (self._spindle_since_s or self.t_s)
            if running < SPINDLE_SPINUP_S:
                return (
                    f"refused: the spindle has run {running:.2f} s; it needs "
                    f"{SPINDLE_SPINUP_S:.1f} s to reach speed"
                )
            if not sensor(view, "pre_pressure"):
                return "refused: no pre-pressure; press the bushing on the plate first"
        elif name.startswith("unlock."):
            module = name.removeprefix("unlock.")
            if not sensor(view, f"docked.{module}"):
                return f"refused: the robot's chuck is not on {module}; dock it first"
            if not sensor(view, "chuck_clamped") or self._commanded("chuck_release"):
                return f"refused: the chuck is not clamped on {module}; clamp it first"
        elif name == "chuck_release":
            for module in self.modules:
                if not sensor(view, f"docked.{module}"):
                    continue
                if self._commanded(f"unlock.{module}") or not sensor(view, f"locked.{module}"):
                    return (
                        f"refused: {module} is docked and unlocked; lock it and wait for "
                        f"locked.{module} before releasing the chuck"
                    )
        return None

    def recover(self) -> list[str]:
        """Acknowledge slave errors and bring every reachable slave back to OP.

        Outputs stay off until requested again. Returns the slaves still lost.
        """
        self.master.bring_up(self.t_s)
        self._check_wkc(self.t_s)
        self._event(
            self.t_s,
            "recovered: " + ", ".join(f"{s.name} {s.status_text}" for s in self.master.slaves),
        )
        return [s.name for s in self.master.slaves if not self.master.reachable(s.name)]

    def process_image(self) -> ProcessImage:
        inputs: dict[str, bool | int | float] = {}
        for slave in self.master.slaves:
            view = self.master.input_image[self.master.input_slice(slave.name)]
            inputs.update(slave.inputs.decode(view))
        outputs = self._io.outputs.decode(self._io_out)
        applied = self.applied_outputs()
        faults = []
        if self.estop_active:
            faults.append(f"e-stop: {self.estop_reason}")
        if not self.master.wkc_ok:
            faults.append(
                f"working counter {self.master.wkc} of {self.master.expected_wkc}: "
                + self._bus_fault()
            )
        faults += [f"{s.name}: {s.status_text}" for s in self.master.slaves if s.error]
        return ProcessImage(
            cycle=self._cycle,
            t_s=self.t_s,
            dc_time_ns=self.master.dc_time_ns(self.t_s),
            slaves={s.name: s.state.name for s in self.master.slaves},
            slave_status={s.name: s.status_text for s in self.master.slaves},
            wkc=self.master.wkc,
            expected_wkc=self.master.expected_wkc,
            inputs=inputs,
            outputs={k: bool(v) for k, v in outputs.items()},
            applied=dict(applied),
            estop=self.estop_active,
            estop_reason=self.estop_reason,
            faults=tuple(faults),
        )

    # -- the plant's side (the simulated world) -----------------------------------------
    def set_input(self, name: str, value: bool) -> None:
        """A sensor of the I/O terminal changes; the PLC sees it at the next exchange."""
        if name not in self._io.inputs:
            raise KeyError(f"PLC has no input {name!r}; inputs: {', '.join(self.input_names)}")
        self._io.inputs.write(self._io.input_image, name, bool(value))

    def applied(self, name: str) -> bool:
        """What the I/O terminal drives on output ``name`` (off unless it is in OP)."""
        try:
            return self.applied_outputs()[name]
        except KeyError:
            raise KeyError(
                f"PLC has no output {name!r}; outputs: {', '.join(self.output_names)}"
            ) from None

    def applied_outputs(self) -> dict[str, bool]:
        """What the I/O terminal drives on every output (decoded once per change)."""
        raw = self._io.applied_outputs()
        if raw != self._applied_raw:
            decoded = self._io.outputs.decode(raw)
            self._applied_raw, self._applied = raw, {k: bool(v) for k, v in decoded.items()}
        return self._applied

    def _reset_tracker_image(self) -> None:
        """No measurement yet: status no_target, NaN values, so nothing reads as fresh."""
        pdo, image = self._tracker.inputs, self._tracker.input_image
        pdo.write(image, "tracker.status", TRACKER_STATUS_CODES[TrackerStatus.NO_TARGET])
        for name in pdo.names:
            if name.endswith("_m") or name.startswith("tracker.q"):
                pdo.write(image, name, math.nan)

    def latch_tracker(self, reading: TrackerReading) -> None:
        """A tracker measurement reaches the measurement slave now; stamp it with its DC time."""
        self._tracker_seq = (self._tracker_seq + 1) & 0xFFFF
        values = [math.nan] * 7
        if reading.ok and reading.position_m is not None:
            values[:3] = reading.position_m.tolist()
            if reading.pose is not None:
                values[3:] = reading.pose.quat.tolist()
        self._tracker_record.write(
            self._tracker.input_image,
            TRACKER_STATUS_CODES[reading.status],
            self._tracker_seq,
            self.master.slave_dc_time_ns("tracker", self.t_s),
            *values,
        )

    def set_robot_state(self, *, moving: bool, settled: bool, joints_rad: ArrayLike) -> None:
        """The robot controller's state words reach the bridge."""
        self._robot_seq = (self._robot_seq + 1) & 0xFFFF
        status = (ROBOT_MOVING if moving else 0) | (ROBOT_SETTLED if settled else 0)
        joints_udeg = np.rint(np.degrees(np.asarray(joints_rad, dtype=float)) * 1e6)
        self._robot_record.write(
            self._robot.input_image, status, self._robot_seq, *joints_udeg.astype(int).tolist()
        )

    @property
    def robot_enabled(self) -> bool:
        """The enable bit the bridge hands to the robot controller (off: stop now).

        Fail-safe as an enabling device is: it drops with an e-stop or the abort input, and
        also when the bridge falls out of OP (watchdog, lost bus), since it then drives 0.
        """
        received = self._robot.applied_outputs()
        return bool(int(self._robot.outputs.read(received, "robot.command")) & ROBOT_ENABLE)

    # -- fault injection ------------------------------------------------------------------
    def stall(self, duration_s: float) -> None:
        """The PLC task freezes for ``duration_s``: no scan, no frames; watchdogs keep time."""
        if duration_s < 0.0:
            raise ValueError(f"duration_s must be ≥ 0, got {duration_s}")
        self._stall_until_s = self.t_s + duration_s
        self._event(self.t_s, f"PLC task stalled for {duration_s * 1e3:.0f} ms")

    def lose_slave(self, name: str) -> None:
        """Slave ``name`` drops off the bus; slaves behind it on the line are cut off too."""
        self.master.lose(name)
        self._event(self.t_s, f"slave {name!r} lost")

    def restore_slave(self, name: str) -> None:
        """Slave ``name`` is back, in INIT after its power cycle; `recover` brings it to OP."""
        self.master.restore(name)
        if name == "io":
            self.set_input("estop_ok", True)
        elif name == "tracker":
            self._reset_tracker_image()
        self._event(self.t_s, f"slave {name!r} back on the bus in INIT")

    # -- helpers ----------------------------------------------------------------------------
    def _bus_fault(self) -> str:
        lost = [s.name for s in self.master.slaves if not self.master.reachable(s.name)]
        if lost:
            return "unreachable: " + ", ".join(lost)
        idle = [s.status_text for s in self.master.slaves if s.state < SlaveState.SAFEOP]
        return ("not exchanging: " + ", ".join(idle)) if idle else "unknown"

    def _commanded(self, name: str) -> bool:
        return bool(self._io.outputs.read(self._io_out, name))

    def _clear_outputs(self) -> None:
        self._io_out[:] = bytes(len(self._io_out))
        self._spindle_since_s = None

    def _event(self, t: float, message: str) -> None:
        self.events.append(PlcEvent(t, message))
