"""EtherCAT emulation: slaves with PDO-mapped process images, the state machine, a cyclic master.

Sources: seed 004 sec. 3 (the PLC as EtherCAT master, the tracker measurement slave, the
EL6695 robot bridge) and the EtherCAT specification ETG.1000.6 for the state machine, the
AL status codes, the working counter and the sync-manager watchdog.

What is modelled, and how:

* **Process images.** Each slave has an input image (slave → master) and an output image
  (master → slave), laid out by a `PdoMap`: named booleans packed as bits first, then
  little-endian words at byte offsets, as a PDO mapping does. The master maps every
  slave's images into one logical input and one logical output image (as its FMMUs do)
  and exchanges them in one LRW datagram per cycle.
* **The state machine** INIT → PRE-OP → SAFE-OP → OP (and BOOT from INIT), with only the
  transitions ETG.1000.6 allows. A refused request sets the error flag with AL status
  0x0011; a slave in error refuses every request until it is acknowledged.
  Process data flows in SAFE-OP and OP; only in OP does a slave drive its outputs.
* **The working counter.** In one LRW each slave adds 1 for reading its inputs and 2 for
  taking its outputs, when it is present and in SAFE-OP or OP. The slaves sit on a line:
  losing one (power or cable) loses every slave behind it, so the counter drops.
* **The watchdog.** A slave in OP that receives no outputs for ``watchdog_s`` (the ESC's
  sync-manager watchdog, 100 ms by default) drops its outputs to the safe value (all off)
  and falls to SAFE-OP with the error flag and AL status 0x001B.
* **Distributed clocks.** System time in ns since the start, with each slave's clock
  synchronised to the reference within a residual jitter (tens of ns).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from enum import IntEnum

from devices.sim.seeding import rng_for

__all__ = [
    "AlStatus",
    "EtherCATError",
    "EtherCATMaster",
    "PdoEntry",
    "PdoMap",
    "PdoRecord",
    "Slave",
    "SlaveState",
    "StateTransitionError",
]


class SlaveState(IntEnum):
    """EtherCAT application-layer states, with their AL control/status codes."""

    INIT = 0x01
    PREOP = 0x02
    BOOT = 0x03
    SAFEOP = 0x04
    OP = 0x08

    @property
    def label(self) -> str:
        return {1: "INIT", 2: "PRE-OP", 3: "BOOT", 4: "SAFE-OP", 8: "OP"}[self.value]


class AlStatus(IntEnum):
    """The AL status codes this emulation raises (ETG.1000.6 table 11)."""

    NO_ERROR = 0x0000
    INVALID_STATE_CHANGE = 0x0011
    SYNC_MANAGER_WATCHDOG = 0x001B


_LEGAL: dict[SlaveState, frozenset[SlaveState]] = {
    SlaveState.INIT: frozenset({SlaveState.INIT, SlaveState.PREOP, SlaveState.BOOT}),
    SlaveState.PREOP: frozenset({SlaveState.INIT, SlaveState.PREOP, SlaveState.SAFEOP}),
    SlaveState.SAFEOP: frozenset(
        {SlaveState.INIT, SlaveState.PREOP, SlaveState.SAFEOP, SlaveState.OP}
    ),
    SlaveState.OP: frozenset({SlaveState.INIT, SlaveState.PREOP, SlaveState.SAFEOP, SlaveState.OP}),
    SlaveState.BOOT: frozenset({SlaveState.INIT, SlaveState.BOOT}),
}

_PROCESS_DATA_STATES = frozenset({SlaveState.SAFEOP, SlaveState.OP})


class EtherCATError(RuntimeError):
    """A refused EtherCAT operation; the message names the slave and what to do."""


class StateTransitionError(EtherCATError):
    """A state change that the EtherCAT state machine does not allow."""


_FORMATS = {"u8": "<B", "u16": "<H", "u32": "<I", "u64": "<Q", "i32": "<i", "f64": "<d"}


@dataclass(frozen=True)
class PdoEntry:
    """One named object in a process image: a bit (``bool``) or a little-endian word."""

    name: str
    kind: str  # "bool", "u8", "u16", "u32", "u64", "i32", "f64"
    byte_offset: int
    bit: int = 0


class PdoMap:
    """The layout of a process image: bits packed first, then words, in the given order."""

    def __init__(self, entries: Iterable[tuple[str, str]]) -> None:
        names: list[tuple[str, str]] = list(entries)
        seen: set[str] = set()
        for name, kind in names:
            if name in seen:
                raise ValueError(f"PDO entry {name!r} is mapped twice")
            if kind != "bool" and kind not in _FORMATS:
                known = ", ".join(["bool", *_FORMATS])
                raise ValueError(f"PDO entry {name!r} has unknown type {kind!r}; use {known}")
            seen.add(name)
        bits = [name for name, kind in names if kind == "bool"]
        self._entries: dict[str, PdoEntry] = {
            name: PdoEntry(name, "bool", index // 8, index % 8) for index, name in enumerate(bits)
        }
        offset = math.ceil(len(bits) / 8)
        for name, kind in names:
            if kind != "bool":
                self._entries[name] = PdoEntry(name, kind, offset)
                offset += struct.calcsize(_FORMATS[kind])
        self.size = offset

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[PdoEntry]:
        return iter(self._entries.values())

    @property
    def names(self) -> list[str]:
        return list(self._entries)

    def entry(self, name: str) -> PdoEntry:
        try:
            return self._entries[name]
        except KeyError:
            known = ", ".join(self._entries) or "none"
            raise KeyError(f"no PDO entry {name!r} in this image (entries: {known})") from None

    def read(self, image: bytes | bytearray | memoryview, name: str) -> bool | int | float:
        e = self.entry(name)
        if e.kind == "bool":
            return bool(image[e.byte_offset] >> e.bit & 1)
        return struct.unpack_from(_FORMATS[e.kind], image, e.byte_offset)[0]

    def write(self, image: bytearray | memoryview, name: str, value: bool | int | float) -> None:
        e = self.entry(name)
        if e.kind == "bool":
            if value:
                image[e.byte_offset] |= 1 << e.bit
            else:
                image[e.byte_offset] &= ~(1 << e.bit) & 0xFF
        else:
            struct.pack_into(_FORMATS[e.kind], image, e.byte_offset, value)

    def record(self, names: Sequence[str]) -> PdoRecord:
        """A writer for consecutive word entries, packed in one go (for cyclic data)."""
        entries = [self.entry(n) for n in names]
        offset = entries[0].byte_offset
        for e in entries:
            if e.kind == "bool" or e.byte_offset != offset:
                raise ValueError(f"PDO entries {list(names)} are not consecutive words")
            offset += struct.calcsize(_FORMATS[e.kind])
        fmt = "<" + "".join(_FORMATS[e.kind][1] for e in entries)
        return PdoRecord(struct.Struct(fmt), entries[0].byte_offset)

    def decode(self, image: bytes | bytearray | memoryview) -> dict[str, bool | int | float]:
        """Every entry by name."""
        return {name: self.read(image, name) for name in self._entries}


@dataclass(frozen=True)
class PdoRecord:
    """Consecutive PDO words written with one `struct.Struct`."""

    packer: struct.Struct
    byte_offset: int

    def write(self, image: bytearray | memoryview, *values: int | float) -> None:
        self.packer.pack_into(image, self.byte_offset, *values)


class Slave:
    """An EtherCAT slave: state machine, process images, watchdog, and its clock.

    ``inputs`` is what the slave sends (its application writes ``input_image``);
    ``outputs`` is what it receives. ``applied_outputs`` is what it actually drives: the
    received outputs in OP, the safe value (all zero) in every other state.
    """

    def __init__(
        self,
        name: str,
        inputs: PdoMap,
        outputs: PdoMap,
        *,
        watchdog_s: float = 0.1,
    ) -> None:
        if watchdog_s <= 0.0:
            raise ValueError(f"slave {name!r}: watchdog_s must be positive, got {watchdog_s}")
        self.name = name
        self.inputs = inputs
        self.outputs = outputs
        self.watchdog_s = watchdog_s
        self.input_image = bytearray(inputs.size)
        self.output_image = bytearray(outputs.size)
        self.state = SlaveState.INIT
        self.error = False
        self.al_status = AlStatus.NO_ERROR
        self.present = True
        self.last_output_s = -math.inf
        self.dc_offset_ns = 0

    @property
    def status_text(self) -> str:
        """The state as an operator reads it, e.g. ``SAFE-OP+ERR (0x001B sync manager ...)``."""
        if not self.present:
            return "LOST"
        if not self.error:
            return self.state.label
        reason = self.al_status.name.lower().replace("_", " ")
        return f"{self.state.label}+ERR (0x{self.al_status.value:04X} {reason})"

    def applied_outputs(self) -> bytes:
        if self.present and self.state is SlaveState.OP and not self.error:
            return bytes(self.output_image)
        return bytes(len(self.output_image))

    def request_state(self, target: SlaveState, *, acknowledge: bool = False) -> None:
        """Ask the slave for ``target`` (the master writes AL control).

        Raises `StateTransitionError` for a transition ETG.1000.6 does not allow (and sets the
        error flag with AL status 0x0011), for a slave in error without ``acknowledge``,
        and for SAFE-OP → OP before valid outputs have arrived.
        """
        if not self.present:
            raise EtherCATError(f"slave {self.name!r} is not on the bus (lost); reconnect it")
        if self.error and not acknowledge:
            raise StateTransitionError(
                f"slave {self.name!r} is in {self.status_text}: acknowledge the error "
                f"before requesting {target.label}"
            )
        if target not in _LEGAL[self.state]:
            self.error, self.al_status = True, AlStatus.INVALID_STATE_CHANGE
            raise StateTransitionError(
                f"slave {self.name!r}: {self.state.label} → {target.label} is not a legal "
                "EtherCAT transition; go INIT → PRE-OP → SAFE-OP → OP one step at a time"
            )
        if (
            target is SlaveState.OP
            and self.state is not SlaveState.OP
            and self.outputs.size
            and self.last_output_s == -math.inf
        ):
            self.error, self.al_status = True, AlStatus.INVALID_STATE_CHANGE
            raise StateTransitionError(
                f"slave {self.name!r}: SAFE-OP → OP needs valid outputs first; run a "
                "process-data cycle in SAFE-OP"
            )
        self.state = target
        self.error, self.al_status = False, AlStatus.NO_ERROR
        if target not in _PROCESS_DATA_STATES:
            self.last_output_s = -math.inf

    def check_watchdog(self, t_s: float) -> bool:
        """Trip the sync-manager watchdog if outputs stopped arriving; True when it trips."""
        if (
            self.state is SlaveState.OP
            and not self.error
            and self.outputs.size
            and t_s - self.last_output_s > self.watchdog_s
        ):
            self.state = SlaveState.SAFEOP
            self.error, self.al_status = True, AlStatus.SYNC_MANAGER_WATCHDOG
            return True
        return False


class EtherCATMaster:
    """A cyclic master: one LRW process-data exchange per cycle over slaves on a line.

    Stepped in simulated time by its owner (the PLC): `exchange` runs one cycle at ``t_s``.
    """

    def __init__(self, slaves: Sequence[Slave], cycle_s: float = 0.001, seed: int = 0) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0.0):
            raise ValueError(f"EtherCAT cycle_s must be positive, got {cycle_s!r}")
        names = [s.name for s in slaves]
        if len(set(names)) != len(names):
            raise ValueError(f"slave names must be unique, got {names}")
        self.cycle_s = float(cycle_s)
        self.slaves = list(slaves)
        self._by_name = {s.name: s for s in self.slaves}
        self._out_slices: list[slice] = []
        self._in_slices: list[slice] = []
        out_offset = in_offset = 0
        for s in self.slaves:
            self._out_slices.append(slice(out_offset, out_offset + s.outputs.size))
            self._in_slices.append(slice(in_offset, in_offset + s.inputs.size))
            out_offset += s.outputs.size
            in_offset += s.inputs.size
        self.output_image = bytearray(out_offset)  # logical image the PLC program writes
        self.input_image = bytearray(in_offset)  # logical image the PLC program reads
        self.expected_wkc = sum(
            (2 if s.outputs.size else 0) + (1 if s.inputs.size else 0) for s in self.slaves
        )
        self.wkc = 0
        self.cycles = 0
        # Residual DC synchronisation error per slave, ns (drift-compensated clocks).
        rng = rng_for(seed, "ethercat", "dc")
        for s in self.slaves:
            s.dc_offset_ns = int(rng.integers(-20, 21))

    def slave(self, name: str) -> Slave:
        try:
            return self._by_name[name]
        except KeyError:
            known = ", ".join(self._by_name)
            raise KeyError(f"no EtherCAT slave {name!r} (slaves: {known})") from None

    def output_slice(self, name: str) -> slice:
        return self._out_slices[self.slaves.index(self.slave(name))]

    def input_slice(self, name: str) -> slice:
        return self._in_slices[self.slaves.index(self.slave(name))]

    @staticmethod
    def dc_time_ns(t_s: float) -> int:
        """Distributed-clock system time of the reference clock, ns since the start."""
        return round(t_s * 1e9)

    def slave_dc_time_ns(self, name: str, t_s: float) -> int:
        """A slave's own DC time: the reference within its residual synchronisation error.

        An unsigned 64-bit count, so never below 0 (at the start a slave running behind
        the reference reads 0).
        """
        return max(self.dc_time_ns(t_s) + self.slave(name).dc_offset_ns, 0)

    @property
    def wkc_ok(self) -> bool:
        return self.wkc == self.expected_wkc

    def exchange(self, t_s: float) -> int:
        """One cycle: outputs to every reachable slave, inputs back; returns the working counter.

        A slave behind a lost one is unreachable (line topology).
        """
        wkc = 0
        reachable = True
        for s, out_slice, in_slice in zip(
            self.slaves, self._out_slices, self._in_slices, strict=True
        ):
            reachable = reachable and s.present
            if not reachable or s.state not in _PROCESS_DATA_STATES:
                continue
            if s.outputs.size:
                s.output_image[:] = self.output_image[out_slice]
                s.last_output_s = t_s
                wkc += 2
            if s.inputs.size:
                self.input_image[in_slice] = s.input_image
                wkc += 1
        self.wkc = wkc
        self.cycles += 1
        return wkc

    def check_watchdogs(self, t_s: float) -> list[Slave]:
        """Run every slave's watchdog; the slaves that tripped now."""
        return [s for s in self.slaves if s.present and s.check_watchdog(t_s)]

    def reachable(self, name: str) -> bool:
        """Whether frames reach ``name``: it and every slave before it are present."""
        for s in self.slaves:
            if not s.present:
                return False
            if s.name == name:
                return True
        raise KeyError(f"no EtherCAT slave {name!r}")

    def bring_up(self, t_s: float) -> None:
        """Walk every reachable slave to OP the legal way, acknowledging errors on the way.

        INIT → PRE-OP → SAFE-OP, one process-data cycle so that outputs are valid, then OP.
        """
        reachable = [s for s in self.slaves if self.reachable(s.name)]
        for s in reachable:
            if s.error:
                s.request_state(s.state, acknowledge=True)
            if s.state is SlaveState.BOOT:
                s.request_state(SlaveState.INIT)
            if s.state is SlaveState.INIT:
                s.request_state(SlaveState.PREOP)
            if s.state is SlaveState.PREOP:
                s.request_state(SlaveState.SAFEOP)
        self.exchange(t_s)
        for s in reachable:
            s.request_state(SlaveState.OP)

    def lose(self, name: str) -> None:
        """The slave drops off the bus (power or cable); every slave behind it is cut off."""
        self.slave(name).present = False

    def restore(self, name: str) -> None:
        """The slave is back on the bus after a power cycle: in INIT, with empty images."""
        s = self.slave(name)
        if not s.present:
            s.present = True
            s.state, s.error, s.al_status = SlaveState.INIT, False, AlStatus.NO_ERROR
            s.input_image[:] = bytes(len(s.input_image))
            s.output_image[:] = bytes(len(s.output_image))
            s.last_output_s = -math.inf
