"""The robot proxy: its reported state, motions that answer when they have finished.

Before it moves anything a controller takes the cell's lease (`take_lease`); from then on
a sidecar process (`cell.clients.heartbeat`) sends the robot a heartbeat every 40 ms,
which renews the lease and, during a motion, is its watchdog (`cell.safety.lease`); it
stops at once when the controller stops or dies. Motions (a path too), the tool, the soft
servo and arming the real-time loop carry the lease; ``stop`` and ``realtime_stop`` need none.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from typing import TYPE_CHECKING

import zenoh

from cell.bus import Bus, BusClosedError, CommandError, Qos
from cell.clients.base import DEFAULT_STALE_S, DeviceClient
from cell.clients.errors import (
    CellHeld,
    ControllerFault,
    DeviceError,
    DeviceRefused,
    DeviceStalled,
)
from cell.clients.freeze import awake
from cell.geometry import Pose
from cell.path import ToolPath
from cell.pose_model import PoseModel
from cell.protocol import (
    Ack,
    DeviceId,
    Empty,
    ErrorCode,
    Heartbeat,
    LeaseGrant,
    LeaseRelease,
    LeaseRequest,
    MotionResult,
    MovePath,
    MoveRequest,
    PathModel,
    RealtimeStart,
    RealtimeState,
    RealtimeSummary,
    RobotState,
    SetTool,
    SoftServo,
)

if TYPE_CHECKING:
    from cell.clients.heartbeat import HeartbeatSidecar

__all__ = ["HEARTBEAT", "HeartbeatSender", "Robot"]

log = logging.getLogger(__name__)

MAX_RESUMES = 3
"""A move held by the fault monitor (a stream late while it ran) is sent again at most this
often once the stream is back; one held more often fails as `DeviceStalled`."""
FROZEN_WINDOW_S = 10.0
"""A watchdog stop up to this long after this process was frozen is blamed on the freeze."""

HEARTBEAT = Qos(zenoh.CongestionControl.DROP, zenoh.Priority.REAL_TIME, express=True)
"""The heartbeat: first in every queue, unbatched, and dropped rather than queued when the
link is congested (a late heartbeat is worth nothing; the next one comes 50 ms later)."""


class HeartbeatSender:
    """A daemon thread publishing the lease holder's `Heartbeat` every ``period_s``."""

    def __init__(self, bus: Bus, key: str, grant: LeaseGrant) -> None:
        self.grant = grant
        self._session = bus.session
        self._publisher = bus.publisher(key, HEARTBEAT)
        self._stop = threading.Event()
        self.failed: str | None = None
        self._thread = threading.Thread(target=self._run, name="cell heartbeat", daemon=True)
        awake.started()
        self._thread.start()

    def _run(self) -> None:
        period, seq = self.grant.heartbeat_s, 0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                awake.tick(now)
                self._publisher.put(
                    Heartbeat(seq=seq, t_s=now, lease=self.grant.lease, holder=self.grant.holder)
                )
                seq += 1
                self._stop.wait(period)
        except BusClosedError:
            pass
        except zenoh.ZError as exc:
            if not self._session.is_closed():  # else: the session closed under it, as it may
                log.exception("the heartbeat to the robot failed")
                self.failed = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # the robot stops on the silence; say why here
            log.exception("the heartbeat to the robot failed")
            self.failed = f"{type(exc).__name__}: {exc}"
        finally:
            awake.stopped()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(1.0)
        self._publisher.close()


Softness = tuple[float, float, float, float, float, float]
THESIS_SOFTNESS: Softness = (70.0, 100.0, 100.0, 100.0, 100.0, 100.0)
"""SoftAct per axis as the thesis's RAPID program sets it (app. A): axis 1 at 70 %."""


class Robot(DeviceClient[RobotState]):
    """An IRB4400 agent: ``state`` is the report R; ``move_l``/``move_j`` block until done."""

    kind = "robot"
    _lease: LeaseGrant | None = None
    _heartbeat: HeartbeatSender | HeartbeatSidecar | None = None
    _moves_in_flight = 0
    _hold: str | None = None  # why the fault monitor holds motion, or None
    _holds = 0  # holds begun so far

    def __init__(self, bus: Bus, device: DeviceId, *, stale_after_s: float = DEFAULT_STALE_S):
        super().__init__(bus, device, stale_after_s=stale_after_s)
        self._hold_changed = threading.Condition(self._lock)

    # -- holds: a stream late during motion stops it, and the motion resumes once it is back --
    def _hold_condition(self) -> threading.Condition:
        return self._hold_changed

    def hold(self, reason: str) -> bool:
        """Stop the motion because a device's stream is late (the fault monitor's call; the
        stop is sent from a thread of its own); a move of this client's waits, and goes on
        when `release_hold` comes within the stream's limit. True if this began a hold."""
        with self._hold_condition():
            if self._hold is not None:
                return False
            self._hold, self._holds = reason, self._holds + 1
        threading.Thread(target=self._stop_for_hold, name="hold", daemon=True).start()
        return True

    def _stop_for_hold(self) -> None:
        """The stop of a hold, off the monitor's thread: a frozen robot does not answer it,
        and the monitor must go on to raise the e-stop then."""
        try:
            self.stop(timeout_s=2.0)
        except (DeviceError, BusClosedError) as exc:
            log.warning("the hold's stop failed: %s", exc)

    def release_hold(self) -> None:
        changed = self._hold_condition()
        with changed:
            self._hold = None
            changed.notify_all()

    @property
    def held(self) -> str | None:
        """Why motion is held now, or None."""
        return self._hold

    def _wait_released(self, timeout_s: float) -> bool:
        changed = self._hold_condition()
        with changed:
            return changed.wait_for(lambda: self._hold is None, timeout_s)

    @property
    def in_motion(self) -> bool:
        """A motion of this client's is under way, or the robot's last state says it moves:
        the other devices' streams are then held to `cell.clients.base.MOTION_STALE_S`."""
        if self._moves_in_flight > 0:
            return True
        state = None if self._state is None else self._state.latest()
        return state is not None and state.moving

    # -- the cell's lease ---------------------------------------------------------------------
    def take_lease(self, holder: DeviceId, run: str = "", timeout_s: float = 5.0) -> LeaseGrant:
        """Take the cell's exclusive lease and start its heartbeat.

        Raises `CellHeld` naming who holds the cell and since when.
        """
        request = LeaseRequest(
            holder=str(holder), host=socket.gethostname()[:128], pid=os.getpid(), run=run
        )
        try:
            grant = self._call("lease", request, timeout_s)
        except DeviceRefused as exc:
            if exc.code == ErrorCode.HELD:
                raise CellHeld(self.name, exc.code, exc.reason.removeprefix("lease: ")) from None
            raise
        assert isinstance(grant, LeaseGrant)
        if self._lease is not None and self._heartbeat is not None:
            if grant.lease == self._lease.lease:  # its holder asked again (a run's id)
                self._lease = self._heartbeat.grant = grant
                return grant
            self.release_lease()
        self._lease = grant
        key = self.bus.keys.heartbeat(self.device)
        config = getattr(self.bus, "config", None)
        if config is None:  # a Bus made by hand: no config to open a sidecar's session
            self._heartbeat = HeartbeatSender(self.bus, key, grant)
        else:
            from cell.clients.heartbeat import HeartbeatSidecar

            self._heartbeat = HeartbeatSidecar(config, key, grant)
        return grant

    @property
    def lease(self) -> LeaseGrant | None:
        """The lease this client holds, or None."""
        return self._lease

    def release_lease(self, timeout_s: float = 2.0) -> None:
        """Stop the heartbeat and give the lease back (best effort: it lapses anyway)."""
        heartbeat, self._heartbeat = self._heartbeat, None
        lease, self._lease = self._lease, None
        if heartbeat is not None:
            heartbeat.close()
        if lease is not None and self.present:
            with contextlib.suppress(DeviceError, BusClosedError):
                self._call("release", LeaseRelease(lease=lease.lease), timeout_s)

    def close(self) -> None:
        self.release_lease()
        super().close()

    def _lease_id(self) -> str:
        return "" if self._lease is None else self._lease.lease

    def _refused(self, verb: str, exc: CommandError) -> DeviceError:
        """A motion the robot stopped on its watchdog because this controller was frozen is
        the controller's fault, and says so."""
        if exc.code == ErrorCode.WATCHDOG:
            frozen = awake.frozen_for(time.monotonic(), FROZEN_WINDOW_S)
            if frozen is not None:
                return ControllerFault(
                    self.bus.name,
                    "frozen",
                    f"this controller was frozen for {frozen:.1f} s, so the robot stopped its "
                    f"motion: {verb}: {exc.reason}",
                )
        return super()._refused(verb, exc)

    def state(self) -> RobotState:
        """The latest report; raises `DeviceStalled` if it is older than its limit."""
        return self._latest_state()

    def wait_state_after(self, t_or_seq: int | float, timeout_s: float = 2.0) -> RobotState:
        """A state published after a given point: a fresh report R.

        An ``int`` is a ``seq`` of this robot's stream (a later state, or one after the
        agent restarted); a ``float`` is a ``time.monotonic()`` instant of this process
        (a state that arrived after it).
        """
        if isinstance(t_or_seq, bool) or not isinstance(t_or_seq, int | float):
            raise TypeError(
                f"wait_state_after takes a seq (int) or a time (float), not {t_or_seq!r}"
            )
        if isinstance(t_or_seq, int):
            return self._wait_state(
                lambda s: s.wait_newer(t_or_seq, timeout_s),
                f"state after seq {t_or_seq}",
                timeout_s,
            )
        return self._wait_state(lambda s: s.wait_after(t_or_seq, timeout_s), "new state", timeout_s)

    def _move(
        self,
        verb: str,
        T_base_flange: Pose,
        speed_mps: float,
        zone_m: float | None,
        speed_rad_s: float | None,
        configuration: tuple[int, int, int, int] | None,
        timeout_s: float,
    ) -> MotionResult:
        if not isinstance(T_base_flange, Pose):
            raise TypeError(
                f"{verb} takes the target T_base_flange as a Pose, got {T_base_flange!r}"
            )
        request = MoveRequest(
            T_base_flange=PoseModel.from_pose(T_base_flange),
            speed_mps=speed_mps,
            speed_rad_s=speed_rad_s,
            zone_m=zone_m,
            configuration=configuration,
            lease=self._lease_id(),
        )
        for _ in range(MAX_RESUMES + 1):
            holds = self._holds
            with self._lock:
                self._moves_in_flight += 1
            try:
                result = self._call(verb, request, timeout_s)
            except DeviceRefused as exc:
                if exc.code != ErrorCode.STOPPED or self._holds == holds:
                    raise
                why = self._hold or "a stream was late"
                if not self._wait_released(self.stale_after_s):
                    raise DeviceStalled(
                        self.name, "stalled", f"{verb} held and not resumed: {why}"
                    ) from None
                continue  # the stream is back: the same target again, from where it stopped
            finally:
                with self._lock:
                    self._moves_in_flight -= 1
            assert isinstance(result, MotionResult)
            return result
        raise DeviceStalled(
            self.name, "stalled", f"{verb} was held {MAX_RESUMES + 1} times: the cell's streams "
            "keep falling late (an overloaded host or network?)",
        )  # fmt: skip

    def move_l(
        self,
        T_base_flange: Pose,
        *,
        speed_mps: float,
        zone_m: float | None = None,
        speed_rad_s: float | None = None,
        configuration: tuple[int, int, int, int] | None = None,
        timeout_s: float = 60.0,
    ) -> MotionResult:
        """MoveL the flange to ``T_base_flange``; answers when the motion has finished.

        Raises `DeviceRefused` (code unreachable, joint_limit, busy, stopped, estop, fault,
        expired), `DeviceDeadline`, or `DeviceLost` / `DeviceStalled` if the robot vanishes
        or freezes on the way.
        """
        return self._move(
            "move_l", T_base_flange, speed_mps, zone_m, speed_rad_s, configuration, timeout_s
        )

    def move_j(
        self,
        T_base_flange: Pose,
        *,
        speed_mps: float,
        zone_m: float | None = None,
        configuration: tuple[int, int, int, int] | None = None,
        timeout_s: float = 60.0,
    ) -> MotionResult:
        """MoveJ (axes interpolated) to ``T_base_flange``; errors as `move_l`."""
        return self._move(
            "move_j", T_base_flange, speed_mps, zone_m, None, configuration, timeout_s
        )

    def stop(self, timeout_s: float = 5.0) -> None:
        """Controlled stop on the path; a robot standing still is left alone."""
        self._call("stop", Empty(), timeout_s)

    def set_tool(
        self,
        name: str,
        T_flange_tool: Pose,
        mass_kg: float = 0.0,
        cog_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        timeout_s: float = 5.0,
    ) -> None:
        """The active tool (ABB tooldata: the frame and the load)."""
        request = SetTool(
            name=name,
            T_flange_tool=PoseModel.from_pose(T_flange_tool),
            mass_kg=mass_kg,
            cog_m=cog_m,
            lease=self._lease_id(),
        )
        reply = self._call("set_tool", request, timeout_s)
        assert isinstance(reply, Ack)

    def soft_servo(
        self, active: bool, softness_percent: Softness = THESIS_SOFTNESS, timeout_s: float = 5.0
    ) -> None:
        """SoftAct / SoftDeact; returns once the servo has reached it (0.5 s, thesis app. A)."""
        request = SoftServo(
            active=active, softness_percent=softness_percent, lease=self._lease_id()
        )
        self._call("soft_servo", request, timeout_s)

    # -- the real-time loop and path motions (docs/realtime.md) --------------------------------
    def move_path(
        self,
        path: ToolPath,
        T_flange_tcp: Pose,
        *,
        speed_mps: float,
        accel_mps2: float | None = None,
        timeout_s: float | None = None,
    ) -> MotionResult:
        """The TCP along ``path`` (base frame) at ``speed_mps``; answers at the path's end.

        The robot must stand with the TCP at the path's start. The default timeout is the
        path's length at the feed, doubled (a speed override may slow it), plus 30 s. A path
        held by the fault monitor (a stream late while it ran) does not go on from where it
        stopped, as a move does: it fails as `DeviceStalled`, saying why.
        """
        request = MovePath(
            path=PathModel.from_path(path),
            T_flange_tcp=PoseModel.from_pose(T_flange_tcp),
            speed_mps=speed_mps,
            accel_mps2=accel_mps2,
            lease=self._lease_id(),
        )
        if timeout_s is None:
            timeout_s = 2.0 * path.length_m / speed_mps + 30.0
        holds = self._holds
        with self._lock:
            self._moves_in_flight += 1
        try:
            result = self._call("move_path", request, timeout_s)
        except DeviceRefused as exc:
            if exc.code != ErrorCode.STOPPED or self._holds == holds:
                raise
            why = self._hold or "a stream was late"
            raise DeviceStalled(
                self.name,
                "stalled",
                f"move_path held ({why}): a path stopped part of the way does not go on from "
                "there; run its task again once the cell's streams are fresh",
            ) from None
        finally:
            with self._lock:
                self._moves_in_flight -= 1
        assert isinstance(result, MotionResult)
        return result

    def realtime_start(self, request: RealtimeStart, timeout_s: float = 5.0) -> None:
        """Arm the real-time loop in the robot agent's process, fed by the tracker's stream.

        It corrects the robot at rest too, so it needs the cell's lease, as a motion does."""
        request = request.model_copy(update={"lease": self._lease_id()})
        reply = self._call("realtime_start", request, timeout_s)
        assert isinstance(reply, Ack)

    def realtime_stop(self, timeout_s: float = 10.0) -> RealtimeSummary:
        """Disarm the loop; what it did while armed. Like ``stop`` it needs no lease."""
        reply = self._call("realtime_stop", Empty(), timeout_s)
        assert isinstance(reply, RealtimeSummary)
        return reply

    def realtime_state(self) -> RealtimeState | None:
        """The loop's latest published state (None before any, or if not subscribed)."""
        latest = getattr(self, "_realtime", None)
        if latest is None:
            self._realtime = latest = self.bus.latest(
                self.bus.keys.realtime(self.device), RealtimeState
            )
        return latest.latest()
