"""The PLC over Beckhoff ADS: a TwinCAT PLC as the cell's EtherCAT master (seed 004 sec. 3).

A `PlcDriver` speaking ADS through ``pyads`` (an optional dependency: ``pip install
'cell[plc]'``). The PLC program owns the I/O, the interlocks and the e-stop latch, as the
simulated PLC (`devices.sim.plc`) does; this driver reads and writes its process image by
symbol name, in one ADS sum command each way, and subscribes to ADS device notifications
(on change) so that the agent publishes a change at once; a poll every ``poll_s`` catches
what a lost notification would miss.

The symbols (in the global variable list ``prefix``, ``GVL_Cell.`` by default) mirror the
emulated PLC's process image; a name's dots become underscores (``unlock.hexapod-1`` →
``unlock_hexapod_1``):

==========================  ========  ===========================================
``nCycle``                  UDINT     PLC cycles since start
``nWorkingCounter``         UINT      EtherCAT working counter of the last cycle
``nExpectedWorkingCounter`` UINT      what it is with every slave in OP
``nSlave_<slave>``          UINT      AL state of ``io``, ``tracker``, ``robot`` (1, 2, 3, 4, 8)
``bIn_<input>``             BOOL      the I/O terminal's inputs
``bReq_<output>``           BOOL      output requests (this driver writes them)
``bOut_<output>``           BOOL      the outputs the program drives after its interlocks
``sInterlock``              STRING    the program's reason for the last refusal
``bEstopRequest``           BOOL      the e-stop as this driver requests it
``bEstop``, ``sEstopReason`` BOOL, STRING  the latched e-stop and why
==========================  ========  ===========================================

A request is applied by the program within a few cycles; an output it does not energise
within ``apply_timeout_s`` is an interlock refusal, reported with ``sInterlock``. Every
symbol is checked when the driver opens: a PLC program without one is refused, naming it.
"""

from __future__ import annotations

import contextlib
import threading
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cell.protocol import ErrorCode
from devices.agent import DriverError, EventSink, driver_thread
from devices.plc.driver import PlcImage

if TYPE_CHECKING:
    from devices.drivers import DriverContext

__all__ = ["AL_STATES", "AdsConfig", "AdsPlcDriver", "symbol"]

AL_STATES = {1: "INIT", 2: "PREOP", 3: "BOOT", 4: "SAFEOP", 8: "OP"}
"""EtherCAT AL state codes (ETG.1000.6) as the slaves report them."""

SLAVES = ("io", "tracker", "robot")


def symbol(name: str) -> str:
    """An emulated PLC's I/O name as a PLC identifier: dots and dashes become underscores."""
    return name.replace(".", "_").replace("-", "_")


@dataclass(frozen=True)
class AdsConfig:
    """Where the PLC is and what its program calls things (``--driver-config``, TOML)."""

    ams_net_id: str
    ip_address: str
    port: int = 851  # TwinCAT 3's first PLC runtime
    prefix: str = "GVL_Cell."
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    poll_s: float = 0.05
    apply_timeout_s: float = 0.5
    timeout_ms: int = 1000
    source: str = "the ADS config"

    @classmethod
    def for_modules(
        cls, ams_net_id: str, ip_address: str, modules: Sequence[str], **kw: Any
    ) -> AdsConfig:
        """The emulated PLC's I/O for a cell with these module ids (`devices.sim.plc`)."""
        inputs = ["chuck_clamped", "pre_pressure", "depth_reached", "abort", "estop_ok"]
        outputs = ["chuck_release", "spindle_on", "drill_feed"]
        for module in modules:
            inputs += [f"docked.{module}", f"locked.{module}"]
            outputs.append(f"unlock.{module}")
        return cls(ams_net_id, ip_address, inputs=tuple(inputs), outputs=tuple(outputs), **kw)

    @classmethod
    def load(cls, path: Path, modules: Sequence[str]) -> AdsConfig:
        """``[ads]`` with ``ams_net_id``, ``ip_address`` and optionally ``port``, ``prefix``,
        ``poll_s``, ``apply_timeout_s``, ``timeout_ms``; the I/O names are the cell's."""
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise DriverError(
                ErrorCode.BAD_REQUEST, f"{path}: cannot read the ADS config: {exc}"
            ) from exc
        ads = data.get("ads")
        if not isinstance(ads, dict) or "ams_net_id" not in ads or "ip_address" not in ads:
            raise DriverError(
                ErrorCode.BAD_REQUEST,
                f"{path}: needs an [ads] table with ams_net_id and ip_address "
                '(e.g. ams_net_id = "5.80.201.232.1.1", ip_address = "192.168.0.10")',
            )
        known = {"ams_net_id", "ip_address", "port", "prefix", "poll_s", "apply_timeout_s",
                 "timeout_ms"}  # fmt: skip
        unknown = sorted(set(ads) - known)
        if unknown:
            raise DriverError(
                ErrorCode.BAD_REQUEST,
                f"{path}: [ads] has keys it does not know: {unknown}; known: {sorted(known)}",
            )
        extra = {k: v for k, v in ads.items() if k not in ("ams_net_id", "ip_address")}
        return cls.for_modules(
            str(ads["ams_net_id"]), str(ads["ip_address"]), modules, source=str(path), **extra
        )


@dataclass
class _Symbols:
    cycle: str
    wkc: str
    expected_wkc: str
    slaves: dict[str, str]
    inputs: dict[str, str]
    requests: dict[str, str]
    outputs: dict[str, str]
    interlock: str
    estop_request: str
    estop: str
    estop_reason: str
    read: list[str] = field(default_factory=list)

    @classmethod
    def of(cls, config: AdsConfig) -> _Symbols:
        p = config.prefix
        s = cls(
            cycle=f"{p}nCycle",
            wkc=f"{p}nWorkingCounter",
            expected_wkc=f"{p}nExpectedWorkingCounter",
            slaves={name: f"{p}nSlave_{name}" for name in SLAVES},
            inputs={name: f"{p}bIn_{symbol(name)}" for name in config.inputs},
            requests={name: f"{p}bReq_{symbol(name)}" for name in config.outputs},
            outputs={name: f"{p}bOut_{symbol(name)}" for name in config.outputs},
            interlock=f"{p}sInterlock",
            estop_request=f"{p}bEstopRequest",
            estop=f"{p}bEstop",
            estop_reason=f"{p}sEstopReason",
        )
        s.read = [
            s.cycle, s.wkc, s.expected_wkc, *s.slaves.values(), *s.inputs.values(),
            *s.outputs.values(), s.estop, s.estop_reason,
        ]  # fmt: skip
        return s

    def all(self) -> list[str]:
        return [*self.read, *self.requests.values(), self.interlock, self.estop_request]


class AdsPlcDriver:
    """`PlcDriver` for a TwinCAT PLC over ADS (pyads)."""

    def __init__(self, config: AdsConfig, connection: Any | None = None) -> None:
        self.config = config
        self.symbols = _Symbols.of(config)
        self._connection = connection
        self._lock = threading.RLock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._notifications: list[tuple[int, int]] = []
        self._on_change: Callable[[], None] = lambda: None
        self._on_event: EventSink = lambda level, text: None
        self._last_bits: tuple[object, ...] | None = None
        self._indices: dict[str, tuple[int, int]] = {}
        self._sizes = {self.symbols.cycle: 4, self.symbols.wkc: 2, self.symbols.expected_wkc: 2}
        self._sizes.update({name: 2 for name in self.symbols.slaves.values()})
        self.notifications_received = 0
        self.read_errors = 0

    @classmethod
    def from_context(cls, context: DriverContext) -> AdsPlcDriver:
        assert context.config is not None  # DriverType.build checks it
        modules = [m.id for m in context.cell.modules]
        return cls(AdsConfig.load(context.config, modules))

    # -- lifecycle -----------------------------------------------------------------------------
    def open(self, on_change: Callable[[], None], on_event: EventSink | None = None) -> None:
        pyads = _pyads()
        self._on_change = on_change
        if on_event is not None:
            self._on_event = on_event
        cfg = self.config
        if self._connection is None:
            self._connection = pyads.Connection(cfg.ams_net_id, cfg.port, cfg.ip_address)
        try:
            self._connection.open()
            self._connection.set_timeout(cfg.timeout_ms)
            self._check_symbols()
            self._subscribe(pyads)
        except pyads.ADSError as exc:
            raise DriverError(
                ErrorCode.UNREACHABLE,
                f"the PLC at {cfg.ip_address} (AMS {cfg.ams_net_id}:{cfg.port}) does not answer "
                f"over ADS: {exc}; check the route and that the PLC runs ({cfg.source})",
            ) from exc
        self._thread = driver_thread(self._poll, "ads poll", self._on_event)

    def close(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(2.0)
        connection = self._connection
        if connection is None:
            return
        with self._lock:
            for handles in self._notifications:
                with contextlib.suppress(Exception):  # the PLC may be gone; closing anyway
                    connection.del_device_notification(*handles)
            self._notifications.clear()
            connection.close()

    def _open_connection(self) -> Any:
        """The ADS connection `open` made; before it, a clear refusal."""
        if self._connection is None:
            raise DriverError(ErrorCode.UNREACHABLE, "the ADS driver is not open")
        return self._connection

    def _check_symbols(self) -> None:
        """Every symbol the driver uses, with its index group and offset (for notifications)."""
        pyads = _pyads()
        self._indices = {}
        for name in self.symbols.all():
            try:
                info = self._open_connection().get_symbol(name)
            except pyads.ADSError as exc:
                raise DriverError(
                    ErrorCode.BAD_REQUEST,
                    f"the PLC program has no symbol {name!r} ({exc}); docs/payload.md lists "
                    f"what {self.config.prefix.rstrip('.')} must declare ({self.config.source})",
                ) from exc
            self._indices[name] = (int(info.index_group), int(info.index_offset))

    def _subscribe(self, pyads: Any) -> None:
        """ADS notifications on change for everything the agent publishes."""
        s = self.symbols
        watched = [s.wkc, s.estop, *s.slaves.values(), *s.inputs.values(), *s.outputs.values()]

        def changed(notification: Any, name: str) -> None:
            self.notifications_received += 1
            self._on_change()

        for name in watched:
            attrib = pyads.NotificationAttrib(
                self._sizes.get(name, 1), trans_mode=pyads.ADSTRANS_SERVERONCHA
            )
            self._notifications.append(
                self._open_connection().add_device_notification(
                    self._indices[name], attrib, changed
                )
            )

    def _poll(self) -> None:
        while not self._stopping.wait(self.config.poll_s):
            try:
                bits = self.image().bits()
            except DriverError as exc:
                self.read_errors += 1
                if self.read_errors in (1, 10, 100) or self.read_errors % 1000 == 0:
                    self._on_event(
                        "warning", f"ADS read failed ({self.read_errors}×): {exc.reason}"
                    )
                continue
            if bits != self._last_bits:
                self._last_bits = bits
                self._on_change()

    # -- the process image ---------------------------------------------------------------------
    def _read(self, names: list[str]) -> dict[str, Any]:
        pyads = _pyads()
        try:
            with self._lock:
                values: dict[str, Any] = self._open_connection().read_list_by_name(names)
        except (pyads.ADSError, OSError, RuntimeError) as exc:
            raise DriverError(
                ErrorCode.UNREACHABLE, f"ADS read from the PLC failed: {exc}"
            ) from exc
        return values

    def image(self) -> PlcImage:
        s = self.symbols
        v = self._read(s.read)
        return PlcImage(
            cycle=int(v[s.cycle]),
            t_s=time.monotonic(),
            slaves={
                name: AL_STATES.get(int(v[key]), f"0x{int(v[key]):02x}")
                for name, key in s.slaves.items()
            },
            working_counter=int(v[s.wkc]),
            expected_working_counter=int(v[s.expected_wkc]),
            inputs={name: bool(v[key]) for name, key in s.inputs.items()},
            outputs={name: bool(v[key]) for name, key in s.outputs.items()},
            estop=bool(v[s.estop]),
            estop_reason=str(v[s.estop_reason]),
        )

    def set_outputs(self, outputs: Mapping[str, bool]) -> int:
        s = self.symbols
        unknown = [name for name in outputs if name not in s.requests]
        if unknown:
            raise DriverError(
                ErrorCode.BAD_REQUEST,
                f"the PLC has no output {unknown[0]!r}; it has {sorted(s.requests)}",
            )
        if self.image().estop:
            raise DriverError(ErrorCode.ESTOP, "the cell's e-stop is active: outputs stay off")
        requested = {s.requests[name]: bool(value) for name, value in outputs.items()}
        self._write(requested)  # one sum write: the program sees all of them in one cycle
        deadline = time.monotonic() + self.config.apply_timeout_s
        while True:
            image = self.image()
            wrong = [name for name, value in outputs.items() if image.outputs[name] != bool(value)]
            if not wrong:
                return image.cycle
            if image.estop:
                raise DriverError(ErrorCode.ESTOP, f"the e-stop latched: {image.estop_reason}")
            if time.monotonic() >= deadline:
                reason = str(self._read([s.interlock])[s.interlock]) or "no reason given"
                # What the program refused must not stay requested behind the operator's back.
                self._write({s.requests[name]: False for name in wrong if outputs[name]})
                raise DriverError(ErrorCode.INTERLOCK, f"{wrong[0]}: refused by the PLC: {reason}")
            time.sleep(0.005)

    def estop(self, active: bool, reason: str) -> None:
        s = self.symbols
        # Every request is withdrawn, latching or releasing: releasing energises nothing.
        self._write({**{name: False for name in s.requests.values()}, s.estop_request: active})
        deadline = time.monotonic() + self.config.apply_timeout_s
        while True:
            image = self.image()
            if image.estop == active or time.monotonic() >= deadline:
                break
            time.sleep(0.005)
        if not active and image.estop:
            raise DriverError(ErrorCode.ESTOP, f"the e-stop stays active: {image.estop_reason}")
        if active and not image.estop:
            raise DriverError(
                ErrorCode.FAULT,
                f"the PLC did not latch the e-stop within "
                f"{self.config.apply_timeout_s:g} s ({reason}); use the hard e-stop",
            )

    def _write(self, values: dict[str, bool]) -> None:
        pyads = _pyads()
        try:
            with self._lock:
                errors = self._open_connection().write_list_by_name(values)
        except (pyads.ADSError, OSError, RuntimeError) as exc:
            raise DriverError(ErrorCode.UNREACHABLE, f"ADS write to the PLC failed: {exc}") from exc
        bad = {k: e for k, e in (errors or {}).items() if e not in ("no error", 0, None)}
        if bad:
            raise DriverError(ErrorCode.PROTOCOL, f"the PLC refused the ADS write: {bad}")


def _pyads() -> Any:
    try:
        import pyads
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise DriverError(
            ErrorCode.INTERNAL,
            "the ADS driver needs pyads: pip install 'cell[plc]'",
        ) from exc
    return pyads
