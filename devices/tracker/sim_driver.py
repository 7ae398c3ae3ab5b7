"""The simulated laser tracker, sampling the true reflector pose from the bus in real time.

The tracker agent owns the reflectors of the simulated cell (docs/simulation.md): where
each sits (on c1, c2, the chuck, a module's or the drill frame's Capto) and its true pose,
``sim/body/reflector``, which it composes from the true pose of the body carrying it (as
that body's owner publishes it) and the Capto adapter (in the Capto orientation the
operator chose). It owns the ball prism too: ``place_smr`` puts it on a site of a body
(`devices.sim.smr`), whose centre it composes from that body's true pose; selected, the
ball is measured in 3DOF. It serves the operator's ``mount_reflector``, ``place_smr`` and
``break_beam``. Samples come from `devices.sim.tracker.SimTracker`
(noise, ranges, line of sight through the cell's occluders, beam breaks, re-acquisition),
on the tracker's own clock at its sample rate.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from cell.bus import Bus, CommandContext
from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.protocol import (
    Ack,
    DeviceId,
    ErrorCode,
    MountReflector,
    PlaceSmr,
    SimBeamBreak,
    SimModuleTruth,
    SimRobotTruth,
    TrackerMode,
    TrackerStatus,
)
from cell.uncertainty import TrackerModel
from devices.agent import DriverError, EventSink
from devices.sim.reflector import LineOfSight, ReflectorMount, carrier_body, mount_refusal
from devices.sim.seeding import rng_for
from devices.sim.smr import CAPTO_FEATURES, SmrSite, ball_centre, site_body, site_refusal
from devices.sim.tracker import (
    SimTracker,
    SpeedClass,
    TrackerReading,
    tracker_spec,
    uncertainty_model,
)
from devices.sim.tracker import TrackerStatus as SimStatus
from devices.sim.truth import SimWorldError, capto_clamping, resolve_truth, with_seed
from devices.simdriver import SimDriver
from devices.tracker.driver import Reading

__all__ = ["REFLECTOR", "SimTrackerDriver"]

REFLECTOR = "reflector"
"""The name of the cell's 6DOF reflector, as samples and the operator name it."""

SMR = "smr"
"""The name of the 1.5-inch ball prism, a 3DOF target."""

STOPPED_PERIOD_S = 0.1  # a stopped tracker still says so ten times a second
_FACTOR = {SpeedClass.STATIC: 1.0, SpeedClass.SLOW: 2.0, SpeedClass.FAST: 4.0}
_STATUS: dict[SimStatus, TrackerStatus] = {
    SimStatus.OK: "ok",
    SimStatus.NO_TARGET: "no_target",
    SimStatus.BEAM_BROKEN: "beam_broken",
    SimStatus.OUT_OF_ANGLE: "out_of_angle",
    SimStatus.OUT_OF_RANGE: "out_of_range",
    SimStatus.ACQUIRING: "acquiring",
}  # the simulated tracker's status as the protocol spells it


class SimTrackerDriver(SimDriver[Callable[[Reading], None]]):
    """The `TrackerDriver` of the simulated cell."""

    worker = "samples"

    def __init__(self, bus: Bus, device: DeviceId, cell: CellDescription) -> None:
        super().__init__(bus, device, cell)
        self.spec = tracker_spec(cell.tracker.model)
        self.mode: TrackerMode = "6dof" if self.spec.dof == 6 else "3dof"
        self.rate_hz = self.spec.sample_rate_hz
        link = self.link
        self._running = True
        self._robot_truth = link.watch_truth(DeviceId("robot", cell.robot.id), SimRobotTruth)
        self._module_truth = {
            m.id: link.watch_truth(DeviceId("module", m.id), SimModuleTruth) for m in cell.modules
        }
        self._reflector_body = link.body("reflector")
        self._truth = link.truth()
        link.serve("mount_reflector", self._mount_reflector)
        link.serve("place_smr", self._place_smr)
        link.serve("break_beam", self._break_beam)
        self._serve()

    def open(
        self, on_reading: Callable[[Reading], None], on_event: EventSink | None = None
    ) -> None:
        """The protocol's ``open``, its parameters by their names (`SimDriver.open`)."""
        super().open(on_reading, on_event)

    def _build(self, seed: int) -> None:
        cell = with_seed(self.cell, seed)
        self._T_capto_reflector = resolve_truth(cell).T_capto_reflector.matrix
        errors = cell.sim.errors
        self.tracker = SimTracker(
            self.spec, seed, bias_scale=errors.tracker_bias, noise_scale=errors.tracker_noise
        )
        self._rng = rng_for(seed, "tracker", "repeatability")
        self._line_of_sight = LineOfSight(cell.sim.occluders)
        self._reflectors = {REFLECTOR: ReflectorMount(self._T_capto_reflector)}
        if cell.sim.reflector_on is not None:
            self._reflectors[REFLECTOR].mount(cell.sim.reflector_on, self._repeatability())
        self._smr: SmrSite | None = None
        self._selected = REFLECTOR
        self._carrier_motion: (
            tuple[float | None, NDArray[np.float64], str | None, NDArray[np.float64]] | None
        ) = None
        self._t0 = time.monotonic()
        self._index = 0
        self._stamps = rng_for(seed, "tracker", "stamps")
        self._in_flight: deque[tuple[float, Reading]] = deque()  # (due, reading)

    def _repeatability(self) -> NDArray[np.float64]:
        return capto_clamping(self.cell, self._rng)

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
                in_flight = self._in_flight  # a reset starts a new line
                if reading is not None:
                    in_flight.append((t_sample + self.spec.latency_s, self._stamped(reading)))
            while in_flight and in_flight[0][0] <= time.monotonic():
                self._on_update(in_flight.popleft()[1])

    def _stamped(self, reading: Reading) -> Reading:
        """The sample as the controller gets it: after the tracker's latency, stamped with
        its clock's jitter against the controller's (``TrackerSpec.latency_s``)."""
        jitter = self.spec.stamp_jitter_s
        if jitter <= 0.0:
            return reading
        return dataclasses.replace(
            reading, t_s=reading.t_s + jitter * float(self._stamps.standard_normal())
        )

    # -- sampling ------------------------------------------------------------------------------
    def _sample(self, t_s: float) -> Reading | None:
        target = self._selected
        if not self._running:
            if self._index % max(1, round(STOPPED_PERIOD_S * self.rate_hz)):
                return None
            return Reading(t_s, target, "stopped", reason="measurement stopped (stop command)")
        self._drop_from_an_open_chuck()
        if target == SMR:
            return self._sample_smr(t_s)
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
            None if T is None else self._velocity(T, mount.on),
            target=target,
            line_of_sight=line_of_sight,
        )
        if T is not None:
            self._reflector_body.publish(T)
        return self._reading(t_s, target, reading)

    def _velocity(self, T: NDArray[np.float64], on: str | None) -> NDArray[np.float64]:
        """The reflector's velocity from its carrier's truth on that truth's own clock: a
        truth that reaches this agent late and in a burst (a loaded host) is not a target
        moving fast, which would break the beam."""
        latest = self.link.watch_body(carrier_body(on, self.cell)).latest() if on else None
        stamp = latest.t_s if latest is not None else None
        previous = self._carrier_motion
        if stamp is None or previous is None or on != previous[2]:
            self._carrier_motion = (stamp, T[:3, 3].copy(), on, np.zeros(3))
            return np.zeros(3)
        t0, p0, _, velocity = previous
        if t0 is not None and stamp > t0:
            velocity = (T[:3, 3] - p0) / (stamp - t0)
            self._carrier_motion = (stamp, T[:3, 3].copy(), on, velocity)
        return velocity

    def _sample_smr(self, t_s: float) -> Reading:
        site = self._smr
        if site is None:
            return Reading(t_s, SMR, "no_target", reason="no ball is placed", mode="3dof")
        centre = self._smr_centre(site)
        if centre is None:
            why = f"the true pose of the body under the ball ({site.body}) is not known yet"
            return Reading(t_s, SMR, "no_target", reason=why, mode="3dof")
        reading = self.tracker.sample(
            self._index / self.rate_hz,
            Pose.from_translation(centre),
            target=SMR,
            line_of_sight=self._line_of_sight.clear(centre),
            smr=True,
        )
        return self._reading(t_s, SMR, reading)

    def _smr_centre(self, site: SmrSite) -> NDArray[np.float64] | None:
        """The ball's centre from the true pose of the body it rests on (from its owner)."""
        body = site_body(site, self.cell)
        if body == "frame":
            assert self.cell.drill_frame is not None
            body = self.cell.drill_frame.id
        T_world_body = self.link.body_matrix(body)
        if T_world_body is None:
            return None
        hole_xy, diameter = None, 6e-3
        if site.feature == "hole":
            hole_xy = self._drilled().get(site.hole or "")
            if hole_xy is None:
                return None
            assert self.cell.drill_frame is not None
            spec = next(h for h in self.cell.drill_frame.holes if h.id == site.hole)
            diameter = spec.diameter_m
        return ball_centre(site, T_world_body, hole_xy_m=hole_xy, hole_diameter_m=diameter)

    def _drilled(self) -> dict[str, tuple[float, float]]:
        """Each drilled hole's true entry (frame x, y), the last drilled of an id winning."""
        robot = self.link.current(self._robot_truth)
        if robot is None:
            return {}
        return {h.hole_id: h.entry_xy_m for h in robot.holes if h.hole_id is not None}

    def _reflector_matrix(self, target: str) -> NDArray[np.float64] | None:
        mount = self._reflectors[target]
        if mount.on is None:
            return None
        T_world_carrier = self.link.body_matrix(carrier_body(mount.on, self.cell))
        return None if T_world_carrier is None else T_world_carrier @ mount.T_body_reflector

    def _reading(self, t_s: float, target: str, reading: TrackerReading) -> Reading:
        status = _STATUS[reading.status]
        mode: TrackerMode | None = "3dof" if target == SMR else None
        if not reading.ok:
            return Reading(t_s, target, status, reason=reading.reason, mode=mode)
        assert reading.position_m is not None
        distance = float(np.linalg.norm(reading.position_m))
        factor = _FACTOR[reading.speed_class or SpeedClass.STATIC]
        sigma_position = max(self.spec.sigma_m(distance)) * factor
        if reading.pose is None:
            return Reading(
                t_s,
                target,
                "ok",
                position_m=reading.position_m,
                sigma_position_m=sigma_position,
                mode=mode,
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
            smr=None if self._smr is None else self._smr.label(),
        )

    # -- commands -------------------------------------------------------------------------------
    def targets(self) -> tuple[str, ...]:
        with self._lock:
            return (*self._reflectors, SMR)

    def select_target(self, target: str) -> None:
        with self._lock:
            if target not in self._reflectors and target != SMR:
                targets = ", ".join((*self._reflectors, SMR))
                raise DriverError(
                    ErrorCode.NO_TARGET, f"no reflector {target!r}; targets: {targets}"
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

    def uncertainty(self) -> TrackerModel:
        """The model the simulated tracker samples (`devices.sim.tracker.uncertainty_model`)."""
        return uncertainty_model(self.spec)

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
            try:
                mount.mount(request.body, self._repeatability(), request.index)
            except SimWorldError as exc:
                raise DriverError(ErrorCode.INVALID, str(exc)) from exc
            site = self._smr
            if site is not None and site.body == request.body and site.feature in CAPTO_FEATURES:
                self._smr = None  # the adapter goes where the ball was: the ball comes off
            if request.target == self._selected:
                self.tracker.break_beam()  # carried by hand: the beam breaks, then re-locks
            self._publish_truth(force=True)
        where = request.body or "nothing (taken away)"
        return Ack(detail=f"{request.target} mounted on {where}")

    def _place_smr(self, request: PlaceSmr, context: CommandContext) -> Ack:
        with self._lock:
            site = None
            if request.body is not None:
                site = SmrSite(request.body, request.feature, request.u, request.v, request.hole)
                robot = self.link.current(self._robot_truth)
                docked = [
                    module
                    for module, latest in self._module_truth.items()
                    if (truth := self.link.current(latest)) is not None and truth.docked
                ]
                refusal = site_refusal(
                    site,
                    self.cell,
                    reflector_on=self._reflectors[REFLECTOR].on,
                    docked=docked,
                    tool=robot.tool if robot is not None else None,
                    drilled=list(self._drilled()),
                )
                if refusal is not None:
                    raise DriverError(ErrorCode.INVALID, refusal)
            self._smr = site  # carried with the beam on it: the tracker keeps its lock
            self._publish_truth(force=True)
        where = site.label() if site is not None else "nothing (taken away)"
        return Ack(detail=f"ball placed on {where}")

    def _break_beam(self, request: SimBeamBreak, context: CommandContext) -> Ack:
        with self._lock:
            self.tracker.break_beam(request.duration_s)
        return Ack(detail=f"beam interrupted for {request.duration_s:g} s")
