"""The simulated laser tracker, sampling the true reflector pose from the bus in real time.

The tracker agent owns the reflectors of the simulated cell (docs/simulation.md): where
each sits (on c1, c2, the chuck, a module's or the drill frame's Capto) and its true pose,
``sim/body/reflector``, which it composes from the true pose of the body carrying it (as
that body's owner publishes it) and the Capto adapter. It serves the operator's
``mount_reflector`` and ``break_beam``. Samples come from `devices.sim.tracker.SimTracker`
(noise, ranges, line of sight through the cell's occluders, beam breaks, re-acquisition),
on the tracker's own clock at its sample rate.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from cell.bus import Bus, CommandContext
from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.protocol import Ack, DeviceId, ErrorCode, MountReflector, SimBeamBreak, TrackerMode
from devices.agent import DriverError, driver_thread
from devices.sim.reflector import LineOfSight, ReflectorMount, carrier_body, mount_refusal
from devices.sim.seeding import rng_for
from devices.sim.tracker import SimTracker, SpeedClass, TrackerReading, tracker_spec
from devices.sim.truth import capto_clamping, resolve_truth, with_seed
from devices.simlink import SimLink
from devices.tracker.driver import Reading

__all__ = ["REFLECTOR", "SimTrackerDriver"]

REFLECTOR = "reflector"
"""The name of the cell's 6DOF reflector (or SMR), as samples and the operator name it."""

STOPPED_PERIOD_S = 0.1  # a stopped tracker still says so ten times a second
_FACTOR = {SpeedClass.STATIC: 1.0, SpeedClass.SLOW: 2.0, SpeedClass.FAST: 4.0}


class SimTrackerDriver:
    """The `TrackerDriver` of the simulated cell."""

    def __init__(self, bus: Bus, device: DeviceId, cell: CellDescription) -> None:
        self.cell = cell
        self.device = device
        self.spec = tracker_spec(cell.tracker.model)
        self.mode: TrackerMode = "6dof" if self.spec.dof == 6 else "3dof"
        self.rate_hz = self.spec.sample_rate_hz
        self.link = link = SimLink(bus, device, cell.sim.seed)
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._on_reading: Callable[[Reading], None] = lambda reading: None
        self._on_event: Callable[[str, str], None] = lambda level, text: None
        self._running = True
        self._robot_truth = link.watch_truth(DeviceId("robot", cell.robot.id))
        self._module_truth = {
            m.id: link.watch_truth(DeviceId("module", m.id)) for m in cell.modules
        }
        self._reflector_body = link.body("reflector")
        self._truth = link.truth()
        self._build(cell.sim.seed)
        link.serve("mount_reflector", self._mount_reflector)
        link.serve("break_beam", self._break_beam)
        link.serve_reset(self.reset)

    def _build(self, seed: int) -> None:
        cell = with_seed(self.cell, seed)
        self._T_capto_reflector = resolve_truth(cell).T_capto_reflector.matrix
        self.tracker = SimTracker(self.spec, seed)
        self._rng = rng_for(seed, "tracker", "repeatability")
        self._line_of_sight = LineOfSight(cell.sim.occluders)
        self._reflectors = {REFLECTOR: ReflectorMount(self._T_capto_reflector)}
        if cell.sim.reflector_on is not None:
            self._reflectors[REFLECTOR].mount(cell.sim.reflector_on, self._repeatability())
        self._selected = REFLECTOR
        self._t0 = time.monotonic()
        self._index = 0

    def reset(self, seed: int) -> None:
        with self._lock:
            self._build(seed)
            self._publish_truth(force=True)

    def _repeatability(self) -> NDArray[np.float64]:
        return capto_clamping(self.cell, self._rng)

    # -- lifecycle ---------------------------------------------------------------------------
    def open(
        self,
        on_reading: Callable[[Reading], None],
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        self._on_reading = on_reading
        if on_event is not None:
            self._on_event = on_event
        self.link.declare()
        with self._lock:
            self._publish_truth(force=True)
        self._thread = driver_thread(self._run, f"{self.device} samples", self._on_event)

    def close(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def _run(self) -> None:
        """Sample at the tracker's rate on its own clock; samples missed by a late thread are
        skipped (never made up from stale truth)."""
        period = 1.0 / self.rate_hz
        while not self._stopping.is_set():
            with self._lock:
                self._index += 1
                t_sample = self._t0 + self._index * period
            delay = t_sample - time.monotonic()
            if delay > 0.0:
                self._stopping.wait(delay)
            with self._lock:
                late = time.monotonic() - t_sample
                if late > 2.0 * period:
                    self._index += int(late / period)
                    t_sample = self._t0 + self._index * period
                reading = self._sample(t_sample)
                self._publish_truth()
            if reading is not None:
                self._on_reading(reading)

    # -- sampling ------------------------------------------------------------------------------
    def _sample(self, t_s: float) -> Reading | None:
        target = self._selected
        if not self._running:
            if self._index % max(1, round(STOPPED_PERIOD_S * self.rate_hz)):
                return None
            return Reading(t_s, target, "stopped", reason="measurement stopped (stop command)")
        self._drop_from_an_open_chuck()
        mount = self._reflectors[target]
        T = self._reflector_matrix(target)
        if T is None and mount.on is not None:
            # The carrier's owner has not published its truth (yet): nothing to measure, but
            # the tracker keeps its lock, as a real one would on a reflector standing there.
            carrier = carrier_body(mount.on, self.cell)
            why = f"the true pose of {carrier} is not known yet (is its agent running?)"
            return Reading(t_s, target, "no_target", reason=why)
        line_of_sight = True if T is None else self._line_of_sight.clear(T[:3, 3])
        reading = self.tracker.sample(
            self._index / self.rate_hz,  # the tracker's own clock since the session began
            None if T is None else Pose.from_matrix_unchecked(T),
            target=target,
            line_of_sight=line_of_sight,
        )
        if T is not None:
            self._reflector_body.publish(T)
        return self._reading(t_s, target, reading)

    def _reflector_matrix(self, target: str) -> NDArray[np.float64] | None:
        mount = self._reflectors[target]
        if mount.on is None:
            return None
        T_world_carrier = self.link.body_matrix(carrier_body(mount.on, self.cell))
        return None if T_world_carrier is None else T_world_carrier @ mount.T_body_reflector

    def _reading(self, t_s: float, target: str, reading: TrackerReading) -> Reading:
        status = str(reading.status)
        if not reading.ok:
            return Reading(t_s, target, status, reason=reading.reason)  # type: ignore[arg-type]
        assert reading.position_m is not None
        distance = float(np.linalg.norm(reading.position_m))
        factor = _FACTOR[reading.speed_class or SpeedClass.STATIC]
        sigma_position = max(self.spec.sigma_m(distance)) * factor
        if reading.pose is None:
            return Reading(
                t_s, target, "ok", position_m=reading.position_m, sigma_position_m=sigma_position
            )
        return Reading(
            t_s,
            target,
            "ok",
            T_world_reflector=reading.pose.matrix,
            position_m=reading.position_m,
            sigma_position_m=sigma_position,
            sigma_rotation_rad=self.spec.orientation_sigma_rad * factor,
        )

    def _drop_from_an_open_chuck(self) -> None:
        """A reflector in the chuck falls out when the robot's chuck opens."""
        robot = self.link.current(self._robot_truth)
        if robot is None or robot.chuck_closed:
            return
        for name, mount in self._reflectors.items():
            if mount.on == "chuck":
                mount.on = None
                if name == self._selected:
                    self.tracker.break_beam()
                self._on_event("warning", f"{name} fell out of the opened chuck")

    def _publish_truth(self, force: bool = False) -> None:
        self._truth.publish(
            force,
            reflectors={name: mount.on for name, mount in self._reflectors.items()},
            selected=self._selected,
        )

    # -- commands -------------------------------------------------------------------------------
    def targets(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(self._reflectors)

    def select_target(self, target: str) -> None:
        with self._lock:
            if target not in self._reflectors:
                raise DriverError(
                    ErrorCode.NO_TARGET,
                    f"no reflector {target!r}; reflectors: {', '.join(self._reflectors)}",
                )
            if target != self._selected:
                self._selected = target
                self.tracker.break_beam()  # the beam turns to the other target and re-locks
            self._publish_truth(force=True)

    def start(self) -> None:
        with self._lock:
            self._running = True

    def stop(self) -> None:
        with self._lock:
            self._running = False

    # -- sim commands ----------------------------------------------------------------------------
    def _mount_reflector(self, request: MountReflector, context: CommandContext) -> Ack:
        with self._lock:
            robot = self.link.current(self._robot_truth)
            docked = [
                module
                for module, latest in self._module_truth.items()
                if (truth := self.link.current(latest)) is not None and truth.docked
            ]
            if request.body == "chuck" and robot is None:
                raise DriverError(
                    ErrorCode.INVALID,
                    "cannot mount the reflector in the chuck: the robot agent publishes no "
                    "chuck state (is it running?)",
                )
            refusal = mount_refusal(
                request.body,
                self.cell,
                robot.chuck_holds if robot is not None else None,
                robot.chuck_closed if robot is not None else True,
                docked,
            )
            if refusal is not None:
                raise DriverError(ErrorCode.INVALID, refusal)
            mount = self._reflectors.get(request.target)
            if mount is None:
                mount = self._reflectors[request.target] = ReflectorMount(self._T_capto_reflector)
            mount.mount(request.body, self._repeatability())
            if request.target == self._selected:
                self.tracker.break_beam()  # carried by hand: the beam breaks, then re-locks
            self._publish_truth(force=True)
        where = request.body or "nothing (taken away)"
        return Ack(detail=f"{request.target} mounted on {where}")

    def _break_beam(self, request: SimBeamBreak, context: CommandContext) -> Ack:
        with self._lock:
            self.tracker.break_beam(request.duration_s)
        return Ack(detail=f"beam interrupted for {request.duration_s:g} s")
