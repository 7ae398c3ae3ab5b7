"""What every device proxy shares: presence, the state stream, commands with typed errors.

A proxy is built with ``(bus, device)`` and follows the lifecycle ``setup(timeout_s)``
(wait for the device's liveliness token and its first state), use, ``close()``. It never
hangs: a command has a deadline; a device that vanishes ends every command in flight at
once with `DeviceLost`, and one whose state stream goes stale is `DeviceStalled`. The same
proxy serves a simulated or a real agent, local or across the plant network.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import ClassVar, Generic, TypeVar

import zenoh

from cell.bus import (
    AliveWatch,
    Bus,
    CommandError,
    DeadlineError,
    Latest,
    QueryCancelledError,
)
from cell.clients.errors import (
    ControllerFault,
    DeviceDeadline,
    DeviceError,
    DeviceLost,
    DeviceRefused,
    DeviceStalled,
)
from cell.clients.freeze import awake
from cell.protocol import STATE_MODELS, DeviceId, Message, StreamMessage, command

__all__ = ["DEFAULT_STALE_S", "MOTION_STALE_S", "DeviceClient"]

S = TypeVar("S", bound=StreamMessage)

DEFAULT_STALE_S = 2.0
"""A state stream older than this is stale. Every agent publishes at 20 Hz or more even at
rest, and a frozen agent loses its liveliness after its own 1 s lease; 2 s leaves room for
a loaded machine without mistaking it for a fault."""

MOTION_STALE_S = 0.15
"""While the robot moves, a state stream older than this is stale: the robot must stand
still within 250 ms of a frozen device, and a stall found by the monitor (every
`cell.clients.cell.MONITOR_PERIOD_S`) stops it about 50 ms later. Every agent publishes at
20 Hz or more while the robot moves; on this 2-core host under load 4-6 the longest gap
measured was 77 ms (the robot's), 67 ms (the PLC's), 33 ms (the tracker's)."""


def _seconds(value: float) -> str:
    return f"{value:.1f}" if value >= 1.0 else f"{value:.3g}"


class DeviceClient(Generic[S]):
    """Base of the proxies: one device's presence, latest state and commands."""

    kind: ClassVar[str]

    def __init__(self, bus: Bus, device: DeviceId, *, stale_after_s: float = DEFAULT_STALE_S):
        if device.kind != self.kind:
            raise ValueError(f"a {type(self).__name__} proxy cannot serve {device}")
        self.bus = bus
        self.device = device
        self.name = str(device)
        self.stale_after_s = stale_after_s
        self._lock = threading.Lock()
        self._inflight: set[zenoh.CancellationToken] = set()
        self._fault: DeviceError | None = None
        self._listeners: list[Callable[[DeviceError | None], None]] = []
        self._watch: AliveWatch | None = None
        self._state: Latest[S] | None = None
        self._appeared_at: float | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    def subscribe(self) -> None:
        """Declare the liveliness watch and the state subscription (no waiting)."""
        if self._watch is not None:
            return
        keys = self.bus.keys
        model: type[S] = STATE_MODELS[self.kind]  # type: ignore[assignment]
        self._state = self.bus.latest(keys.state(self.device), model)
        self._watch = self.bus.watch_alive(
            self._appeared, self._vanished, key=keys.alive(self.device)
        )

    def setup(self, timeout_s: float = 10.0) -> None:
        """Wait for the device's liveliness token, then for its first state."""
        self.subscribe()
        self.wait_present(timeout_s)

    def wait_present(self, timeout_s: float) -> None:
        assert self._watch is not None
        assert self._state is not None
        try:
            self._watch.wait_for(self.device, timeout_s)
        except DeadlineError:
            raise DeviceLost(
                self.name,
                "lost",
                f"did not appear on the bus within {_seconds(timeout_s)} s (no liveliness "
                f"token {self.bus.keys.alive(self.device)}): is its agent running and "
                "connected to the same router?",
            ) from None
        try:
            self._state.wait_newer(None, timeout_s)
        except DeadlineError:
            raise DeviceStalled(
                self.name,
                "stalled",
                f"holds a liveliness token but published no state within {_seconds(timeout_s)} s",
            ) from None

    def resync(self) -> bool:
        """Ask the router whether the device holds its token (see `AliveWatch.resync`)."""
        if self._watch is None:
            return False
        return self.device in self._watch.resync()

    @property
    def present(self) -> bool:
        """Whether the device holds its liveliness token now."""
        return self._watch is not None and self._watch.is_alive(self.device)

    def close(self) -> None:
        self._cancel_inflight()
        for item in (self._watch, self._state):
            if item is not None:
                item.close()

    # -- faults -------------------------------------------------------------------------------
    def add_listener(self, listener: Callable[[DeviceError | None], None]) -> None:
        """``listener(fault)`` on vanish or stall, ``listener(None)`` when the device is back."""
        self._listeners.append(listener)

    def _appeared(self, device: DeviceId) -> None:
        self._appeared_at = time.monotonic()  # its stream's age counts from here
        with self._lock:
            recovered = self._fault is not None
            self._fault = None
        if recovered:
            for listener in self._listeners:
                listener(None)

    def _vanished(self, device: DeviceId) -> None:
        self.report(
            DeviceLost(
                self.name,
                "lost",
                "its liveliness token vanished: the agent was killed or crashed, or the "
                "network or the router is down",
            )
        )

    def report(self, fault: DeviceError) -> None:
        """Hold ``fault``, end the commands in flight with it, tell the listeners."""
        with self._lock:
            if self._fault is not None and type(self._fault) is type(fault):
                return
            if isinstance(self._fault, DeviceLost):
                return  # a lost device does not get stale on top
            self._fault = fault
        self._cancel_inflight()
        for listener in self._listeners:
            listener(fault)

    def clear_stall(self) -> None:
        """The state stream is fresh again after a stall."""
        with self._lock:
            if not isinstance(self._fault, DeviceStalled):
                return
            self._fault = None
        for listener in self._listeners:
            listener(None)

    @property
    def fault(self) -> DeviceError | None:
        return self._fault

    def state_age_s(self) -> float | None:
        """How old the latest state is (None before the first); a device that came back
        is given its limit to publish again before its old state counts."""
        assert self._state is not None
        age = self._state.age_s()
        if age is not None and self._appeared_at is not None:
            age = min(age, time.monotonic() - self._appeared_at)
        return age

    def stale_fault(self, in_motion: bool = False) -> DeviceError | None:
        """A `DeviceStalled` when the state stream is older than its limit, else None.

        ``in_motion``: the robot is moving and the other devices' streams are fresh, so
        the limit is the tighter `MOTION_STALE_S`.

        When this process was itself frozen a moment ago, the stream looks old for that
        reason: the fault is then this controller's (`ControllerFault`, code ``frozen``).
        """
        age = self.state_age_s()
        limit = min(self.stale_after_s, MOTION_STALE_S) if in_motion else self.stale_after_s
        if age is None or age <= limit:
            return None
        frozen = awake.frozen_for(time.monotonic(), self.stale_after_s)
        if frozen is not None:
            return ControllerFault(
                self.bus.name,
                "frozen",
                f"this controller was frozen for {_seconds(frozen)} s, so {self.name}'s state "
                f"looks {_seconds(age)} s old: the pause was the controller's, not the device's",
            )
        assert self._state is not None
        dropped = self._state.drops.last
        why = f"; its stream's last dropped sample: {dropped}" if dropped else ""
        return DeviceStalled(
            self.name,
            "stalled",
            f"its state is {_seconds(age)} s old (limit {_seconds(limit)} s"
            f"{' while the robot moves' if in_motion else ''}): "
            f"the agent is frozen, overloaded or cut off from the router{why}",
        )

    def _cancel_inflight(self) -> None:
        with self._lock:
            tokens, self._inflight = self._inflight, set()
        for token in tokens:
            token.cancel()

    def _raise_if_gone(self) -> None:
        fault = self._fault
        if fault is not None:
            raise fault
        if not self.present:
            raise DeviceLost(self.name, "lost", "holds no liveliness token: is its agent running?")

    # -- state and commands -------------------------------------------------------------------
    def _latest_state(self) -> S:
        """The newest state; raises if the device is gone or its stream is stale."""
        self._raise_if_gone()
        assert self._state is not None
        stale = self.stale_fault()
        if stale is not None:
            raise stale
        state = self._state.latest()
        if state is None:
            dropped = self._state.drops.last
            why = f" that decodes ({dropped})" if dropped else " yet"
            raise DeviceStalled(self.name, "stalled", f"has published no state{why}")
        return state

    def _wait_state(self, wait: Callable[[Latest[S]], S], what: str, timeout_s: float) -> S:
        self._raise_if_gone()
        assert self._state is not None
        try:
            return wait(self._state)
        except DeadlineError:
            self._raise_if_gone()
            raise DeviceDeadline(
                self.name, "deadline", f"no {what} within {_seconds(timeout_s)} s"
            ) from None

    def _call(self, verb: str, request: Message, timeout_s: float) -> Message:
        """Command ``verb``; agent refusals, silence and vanishing become typed errors."""
        return self._call_sole(verb, request, timeout_s, sole=False)[0]

    def _call_sole(
        self, verb: str, request: Message, timeout_s: float, *, sole: bool = True
    ) -> tuple[Message, str | None]:
        """`_call`, and the replying session; with ``sole``, a second reply raises
        `cell.bus.ReplyConflictError` (`cell.bus.Client.query_sole`)."""
        self._raise_if_gone()
        token = zenoh.CancellationToken()
        with self._lock:
            self._inflight.add(token)
        try:
            if not sole:
                return self.bus.call(self.device, verb, request, timeout_s, cancel=token), None
            spec = command(self.device.kind, verb)
            key = self.bus.keys.cmd(self.device, verb)
            return self.bus.query_sole(key, request, spec.reply, timeout_s, cancel=token)
        except QueryCancelledError:
            fault = self._fault
            if fault is None:
                fault = DeviceLost(self.name, "lost", f"vanished while {verb} was running")
            raise type(fault)(fault.device, fault.code, f"{verb}: {fault.reason}") from None
        except CommandError as exc:
            raise self._refused(verb, exc) from None
        except DeadlineError as exc:
            self._raise_if_gone()
            raise DeviceDeadline(self.name, "deadline", str(exc)) from None
        finally:
            with self._lock:
                self._inflight.discard(token)

    def _refused(self, verb: str, exc: CommandError) -> DeviceError:
        """The error of a ``reply_err``; kinds map their own codes (the tracker's statuses)."""
        return DeviceRefused(self.name, exc.code, f"{verb}: {exc.reason}")
