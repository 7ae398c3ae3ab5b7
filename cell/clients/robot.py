"""The robot proxy: its reported state, motions that answer when they have finished.

Before it moves anything a controller takes the cell's lease (`take_lease`); from then on
a sidecar process (`cell.clients.heartbeat`) sends the robot a heartbeat every 40 ms,
which renews the lease and, during a motion, is its watchdog (`cell.safety.lease`); it
stops at once when the controller stops or dies. Motions, the tool and the soft servo
carry the lease; ``stop`` needs none.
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
from cell.clients.base import DeviceClient
from cell.clients.errors import CellHeld, ControllerFault, DeviceError, DeviceRefused
from cell.clients.freeze import awake
from cell.geometry import Pose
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
    MoveRequest,
    PathRequest,
    RobotState,
    SetTool,
    SoftServo,
)

if TYPE_CHECKING:
    from cell.clients.heartbeat import HeartbeatSidecar

__all__ = ["HEARTBEAT", "HeartbeatSender", "Robot"]

log = logging.getLogger(__name__)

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
        with self._lock:
            self._moves_in_flight += 1
        try:
            result = self._call(verb, request, timeout_s)
        finally:
            with self._lock:
                self._moves_in_flight -= 1
        assert isinstance(result, MotionResult)
        return result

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

    def move_path(
        self,
        targets: list[Pose],
        *,
        speed_mps: float,
        accel_mps2: float = 2.0,
        zone_m: float | None = None,
        timeout_s: float = 120.0,
    ) -> MotionResult:
        """MoveL through every target (T_base_flange) at ``speed_mps`` without stopping at
        them, from where the robot stands; answers when the path has ended. Errors as
        `move_l`."""
        if not all(isinstance(target, Pose) for target in targets):
            raise TypeError("move_path takes its targets T_base_flange as Poses")
        request = PathRequest(
            targets=[PoseModel.from_pose(target) for target in targets],
            speed_mps=speed_mps,
            accel_mps2=accel_mps2,
            zone_m=zone_m,
            lease=self._lease_id(),
        )
        result = self._call("move_path", request, timeout_s)
        assert isinstance(result, MotionResult)
        return result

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
