"""The simulated ABB IRB4400 and its S4 controller, stepped in simulated time.

What it believes and reports is the nominal model of thesis appendix B
(`cell.kinematics.irb4400`); what moves is a true arm with the error sources
of `devices.sim.robot_errors`. Per 4 ms interpolation tick:

1. the interpolator gives the set-point u (MoveL/MoveJ, plus the summed
   set-point corrections, Bath 5.1);
2. the servo turns it into motor angles m, which the encoders see; under soft
   servo an external wrench also displaces the motors, and the arm with them;
3. the gearbox turns m into arm angles through backlash and stick-slip;
4. gravity, payload and the external wrench deflect the gearboxes, δq = K⁻¹·τ,
   and tilt the mounting;
5. the true arm's forward kinematics, tilted, gives the true flange.

The robot reports ``T_base_flange`` as the nominal FK of its encoder angles
(what CRobT would return, and what the thesis calls R); it never reports the
truth. ``true_flange_pose`` is the truth, in the base frame, for the simulated
world to place the reflector and tools. ``latency`` samples how long the S4
controller takes to answer (thesis tables 5.2-5.4); the robot agent waits that
long, the model itself answers at once. All units SI; poses are T_base_flange.

Use::

    robot = SimRobot(seed=7)
    robot.move_l(Pose.from_quat([1.0, 0.5, 1.2], [0, 1, 0, 0]), speed_mps=0.1)
    while robot.moving or not robot.settled:
        robot.step(0.004)
    robot.reported_flange_pose(), robot.true_flange_pose()
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose
from cell.kinematics import (
    Configuration,
    KinematicsError,
    SerialArm,
    UnreachableError,
    irb4400,
)
from cell.path import ToolPath
from cell.se3 import matrix_from_rotvec, transform_from_rotvec
from devices.sim.drive import Servo, Transmission
from devices.sim.latency import ControllerLatency
from devices.sim.motion import JointMotion, LinearMotion, Motion, plan_move_j, plan_move_l
from devices.sim.path_motion import PathMotion, plan_path
from devices.sim.robot_errors import (
    GravityModel,
    RobotErrorParams,
    payload_wrench,
    perturbed_arm,
)
from devices.sim.stiction import Stiction

__all__ = ["HOME_JOINTS_RAD", "WRENCH_LAG_TICKS", "MotionStatus", "RobotBusyError", "SimRobot"]

TICK_S = 0.004
"""Interpolation and RSI cycle of the controller (Bath 5.1: every 4 ms)."""

HOME_JOINTS_RAD = np.array([0.0, 0.0, 0.0, 0.0, math.radians(30.0), 0.0])
"""Where a new robot stands: the calibration position with axis 5 off its singularity."""

WRENCH_LAG_TICKS = 2
"""A wrench set after tick n moves the true flange from tick n + 2: the gearboxes deflect on
the arm as it stood one tick ago, and the soft servo moves the motors in the next tick."""

FINE_BAND_RAD = 2e-6
"""A fine point is reached when every axis's servo error is below this (≈ 4 µm at 2 m)."""
FINE_RATE_RAD_S = 2e-5
MAX_CORRECTION_M = 1e-3
MAX_CORRECTION_RAD = 2e-3
"""Largest single set-point correction: 1 mm per 4 ms tick is 0.25 m/s."""

DEFAULT_ACCEL_MPS2 = 2.0
DEFAULT_ROT_SPEED_RAD_S = math.radians(500.0)  # RAPID speeddata v_ori of v100 and up
DEFAULT_ROT_ACCEL_RAD_S2 = 10.0

_TICK_NS = 4_000_000
_QUIET_RAD = 1e-13  # below this the state no longer changes: skip the physics at rest

Phase = Literal["moving", "settling", "done", "stopping", "stopped"]


class RobotBusyError(RuntimeError):
    """A motion command arrived while the robot is still executing the previous one."""


@dataclass(frozen=True)
class MotionStatus:
    """Where the current (or last) motion is: its kind, phase and path fraction.

    ``phase``: "moving" (set-point under way), "settling" (fine point: set-point
    arrived, servo settling), "done", "stopping" / "stopped" after `stop()`.
    A zone motion is "done" as soon as the set-point is within its zone.
    """

    kind: Literal["MoveL", "MoveJ", "MovePath"]
    phase: Phase
    progress: float
    target: Pose
    started_s: float
    finished_s: float | None
    fault: str | None = None


class SimRobot:
    """An IRB4400 on an S4 controller: nominal belief, perturbed truth, 4 ms ticks.

    ``seed`` draws the true geometry (and seeds the latency sampler ``latency``);
    the same seed always gives the same robot and bit-identical trajectories.
    """

    def __init__(
        self,
        params: RobotErrorParams | None = None,
        seed: int = 0,
        joints_rad: ArrayLike | None = None,
        nominal: SerialArm | None = None,
    ) -> None:
        self.params = params if params is not None else RobotErrorParams()
        self.nominal = nominal if nominal is not None else irb4400()
        geometry_seed, latency_seed = np.random.SeedSequence(seed).spawn(2)
        self.true_arm = perturbed_arm(
            self.nominal, self.params, np.random.default_rng(geometry_seed)
        )
        self.latency = ControllerLatency(np.random.default_rng(latency_seed))
        self.seed = seed
        p = self.params
        q0 = HOME_JOINTS_RAD.copy() if joints_rad is None else np.array(joints_rad, dtype=float)
        self.nominal.check_limits(q0)
        self._max_speed = np.array(p.max_speed_rad_s)
        self._max_accel = np.array(p.max_accel_rad_s2)
        self._stiffness = np.array(p.stiffness_Nm_per_rad)
        self._gravity = GravityModel(self.true_arm, p.links)
        self._mounting_stiffness = p.mounting_stiffness_Nm_per_rad
        self._servo = Servo(
            p.servo_bandwidth_hz, p.servo_damping, p.feedforward_residual, TICK_S, q0
        )
        self._transmission = Transmission(p.backlash_rad, p.resolution_rad, q0)
        self._stiction = Stiction(
            p.stiction_rad, p.stiction_integral_s, p.stiction_release_s, TICK_S, q0
        )
        self._setpoint = q0.copy()
        self._hold = q0.copy()  # set-point at rest, before corrections
        self._motor = q0.copy()  # encoder angles
        self._payload_mass = 0.0
        self._payload_com = np.zeros(3)
        self._external_wrench = np.zeros(6)
        self._softness = np.zeros(6)  # percent, as SoftAct
        self._softness_target = np.zeros(6)
        self._soft_deflection = _ZERO6
        self._soft_any = False
        self._soft_ramping = False
        self._soft_rate = np.zeros(6)  # percent per second
        self._has_wrench = False
        self._deflection = np.zeros(6)
        self._hold_config = self.nominal.configuration(q0)
        self._correction_p = _ZERO3
        self._correction_R = _IDENTITY3
        self._correction_changed = False
        self._realtime_p = _ZERO3  # the sensor interface's offset (RSI, EGM): never folded
        self._realtime_R = _IDENTITY3
        self._realtime_changed = False
        self._override = 1.0
        self._T_planned: NDArray[np.float64] | None = None  # set-point without the offset
        self._motion: Motion | None = None
        self._queued: Motion | None = None
        self._motion_start_s = 0.0
        self._progress = 0.0
        self._phase: Phase | None = None
        self._status: MotionStatus | None = None
        self._fault: str | None = None
        self._ticks = 0
        self._time_ns = 0
        self._quiescent = False
        self._reported: Pose | None = None
        self._true_joints = q0.copy()
        self._T_true = self.true_arm.forward_matrix(q0)
        self._frames: NDArray[np.float64] | None = None
        for _ in range(8):  # start at rest, sagged under gravity
            self._statics()

    # -- state --------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time since construction."""
        return self._time_ns * 1e-9

    @property
    def joints_rad(self) -> NDArray[np.float64]:
        """Encoder angles of the six axes (what the controller measures)."""
        return self._motor.copy()

    @property
    def setpoint_rad(self) -> NDArray[np.float64]:
        """The interpolator's current set-point (commanded axis angles)."""
        return self._setpoint.copy()

    @property
    def true_joints_rad(self) -> NDArray[np.float64]:
        """Simulation truth: the arm's actual axis angles after backlash and deflection."""
        return self._true_joints.copy()

    @property
    def moving(self) -> bool:
        """The set-point is under way (a motion or a controlled stop is executing)."""
        return self._motion is not None or self._queued is not None

    @property
    def settled(self) -> bool:
        """Not moving, no correction pending, and the servo at rest within the fine-point band."""
        return (
            not self.moving
            and not self._correction_changed
            and self._servo.quiet(FINE_BAND_RAD, FINE_RATE_RAD_S)
            and not self._stiction.holding(FINE_BAND_RAD)
        )

    @property
    def motion(self) -> MotionStatus | None:
        """Status of the current or last motion (None before the first)."""
        if self._status is None:
            return None
        return dataclasses.replace(self._status, progress=self._progress)

    @property
    def fault(self) -> str | None:
        """Why the last motion was stopped by the controller itself, if it was."""
        return self._fault

    @property
    def softness_percent(self) -> NDArray[np.float64]:
        """The soft servo's current softness per axis (0 = stiff), as SoftAct sets it."""
        return self._softness.copy()

    def reported_flange_pose(self) -> Pose:
        """T_base_flange as the controller reports it: nominal FK of the encoder angles."""
        if self._reported is None:
            self._reported = Pose.from_matrix_unchecked(self.nominal.forward_matrix(self._motor))
        return self._reported

    def true_flange_pose(self) -> Pose:
        """Simulation truth: T_base_flange of the real arm. Never reported to the controller."""
        return Pose.from_matrix_unchecked(self._T_true.copy())

    @property
    def wrench_lag_ticks(self) -> int:
        return WRENCH_LAG_TICKS

    def flange_compliance(self) -> NDArray[np.float64]:
        """6×6 compliance of the true flange under a wrench on it, as `_statics` applies one:
        (v, ω) per (f, τ), base axes, about the flange.

        J·diag(1/k + softness/(100·ratio·k))·Jᵀ for the gearboxes and the soft servo, plus
        the mounting's tilt about the base origin, θ = M_xy / k_mounting.
        """
        F = self._frames if self._frames is not None else self.true_arm.frames(self._true_joints)
        J = self.true_arm.jacobian_from_frames(F)
        joint = (
            1.0 + self._softness / (100.0 * self.params.soft_servo_min_ratio)
        ) / self._stiffness
        C = (J * joint) @ J.T
        x, y, z = F[6, :3, 3]
        G = np.zeros((6, 2))  # the flange's twist per unit tilt about base x and y
        G[:3, 0], G[:3, 1] = (0.0, -z, y), (z, 0.0, -x)
        G[3, 0] = G[4, 1] = 1.0
        return C + (G @ G.T) / self._mounting_stiffness

    # -- commands -----------------------------------------------------------------------
    def move_l(
        self,
        target: Pose,
        speed_mps: float,
        zone_m: float = 0.0,
        rot_speed_rad_s: float = DEFAULT_ROT_SPEED_RAD_S,
        accel_mps2: float = DEFAULT_ACCEL_MPS2,
    ) -> None:
        """MoveL: the flange in a straight line to ``target`` (T_base_flange), orientation slerped.

        ``zone_m`` = 0 is a fine point (RAPID ``fine``): the motion is done when
        the arm has settled. A zone > 0 (``z1`` is 0.001) is done once the
        set-point is that close to the target; a motion commanded then is queued
        and starts where this one ends (no corner blending). Raises
        `KinematicsError` (unreachable, joint limit, singularity on the way)
        before anything moves, and `RobotBusyError` while a motion executes.
        """
        if not isinstance(target, Pose):
            raise TypeError(f"MoveL target must be a Pose (T_base_flange), got {target!r}")
        zone = _check_zone(zone_m)

        def plan(start: NDArray[np.float64]) -> Motion:
            return plan_move_l(
                self.nominal,
                start,
                target,
                speed_mps,
                rot_speed_rad_s,
                accel_mps2,
                DEFAULT_ROT_ACCEL_RAD_S2,
                self._max_speed,
                self._max_accel,
                zone,
            )

        self._accept(plan)

    def move_j(
        self,
        target: Pose | ArrayLike,
        speed_fraction: float = 0.5,
        zone_m: float = 0.0,
        config: Configuration | None = None,
    ) -> None:
        """MoveJ to a flange pose, or MoveAbsJ to axis angles (rad); axes move synchronised.

        A pose is solved in ``config``, else nearest the current axes. The
        slowest axis runs at ``speed_fraction`` of its top speed. Zones and
        errors as `move_l`.
        """
        zone = _check_zone(zone_m)
        if not isinstance(target, Pose):
            q_target = np.array(target, dtype=float)
            if q_target.shape != (6,) or not np.all(np.isfinite(q_target)):
                raise ValueError(f"MoveJ axis target must be 6 finite angles in rad, got {target}")

        def plan(start: NDArray[np.float64]) -> Motion:
            if isinstance(target, Pose):
                q, pose = self.nominal.inverse(target, config=config, near=start), target
            else:
                q, pose = q_target, self.nominal.forward(q_target)
            return plan_move_j(
                self.nominal,
                start,
                q,
                pose,
                speed_fraction,
                self._max_speed,
                self._max_accel,
                zone,
            )

        self._accept(plan)

    def move_path(
        self,
        path: ToolPath,
        speed_mps: float,
        T_flange_tcp: ArrayLike | None = None,
        accel_mps2: float = DEFAULT_ACCEL_MPS2,
        rot_speed_rad_s: float = DEFAULT_ROT_SPEED_RAD_S,
    ) -> None:
        """Follow a tool path (base frame) at ``speed_mps``, the tool at ``T_flange_tcp``.

        The TCP must stand at the path's start. The motion ends at rest at the path's end
        (a fine point); the speed override (`set_override`) scales its feed. Errors as
        `move_l`.
        """
        if not isinstance(path, ToolPath):
            raise TypeError(f"move_path needs a cell.path.ToolPath, got {path!r}")
        tool = np.eye(4) if T_flange_tcp is None else np.asarray(T_flange_tcp, dtype=float)

        def plan(start: NDArray[np.float64]) -> Motion:
            return plan_path(
                self.nominal,
                start,
                path,
                tool,
                speed_mps,
                accel_mps2,
                rot_speed_rad_s,
                self._max_speed,
            )

        self._accept(plan)

    def set_override(self, fraction: float) -> None:
        """The speed override of path motions, 0 < fraction ≤ 1 (KRL $OV_PRO, RAPID VelSet)."""
        if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
            raise ValueError(f"speed override must be in (0, 1], got {fraction}")
        self._override = float(fraction)

    @property
    def override(self) -> float:
        return self._override

    def set_realtime_correction(
        self, translation_m: ArrayLike, rotation_rad: ArrayLike = (0.0, 0.0, 0.0)
    ) -> None:
        """The sensor interface's cumulative offset of the set-point (Bath 5.1; RSI, EGM).

        Base frame: ``translation_m`` is added to the flange position, the rotation vector
        ``rotation_rad`` turns the flange about its own point. Unlike `add_correction` it is
        never folded into a motion: it offsets whatever the interpolator plans, moving or at
        rest, until it is set again (zero to end it). Raises `ValueError` when it changes by
        more than 1 mm / 2 mrad in one call.
        """
        p = np.array(translation_m, dtype=float)
        w = np.array(rotation_rad, dtype=float)
        if (
            p.shape != (3,)
            or w.shape != (3,)
            or not (np.all(np.isfinite(p)) and np.all(np.isfinite(w)))
        ):
            raise ValueError(f"realtime correction needs two finite 3-vectors, got {p}, {w}")
        R = matrix_from_rotvec(w)
        step = float(np.linalg.norm(p - self._realtime_p))
        turn = _angle(R @ self._realtime_R.T)
        if step > MAX_CORRECTION_M or turn > MAX_CORRECTION_RAD:
            raise ValueError(
                f"realtime correction changes by {step * 1e3:.3f} mm / {turn * 1e3:.3f} mrad in "
                f"one cycle; at most {MAX_CORRECTION_M * 1e3:g} mm / "
                f"{MAX_CORRECTION_RAD * 1e3:g} mrad"
            )
        zero = not p.any() and not w.any()
        self._realtime_p = _ZERO3 if zero else p
        self._realtime_R = _IDENTITY3 if zero else R
        self._realtime_changed = True
        self._quiescent = False

    def fold_realtime_correction(self) -> None:
        """At rest, make the realtime offset part of the held set-point: the robot stays
        where it is and later motions start from there (the sensor interface is closed)."""
        if self._motion is not None or (
            self._realtime_R is _IDENTITY3 and self._realtime_p is _ZERO3
        ):
            return
        self._hold = self._setpoint.copy()
        self._hold_config = self.nominal.configuration(self._hold)
        self._correction_p, self._correction_R = _ZERO3, _IDENTITY3
        self._realtime_p, self._realtime_R = _ZERO3, _IDENTITY3
        self._T_planned = None

    def planned_flange_matrix(self) -> NDArray[np.float64]:
        """T_base_flange of the interpolator's set-point without the realtime offset."""
        if self._T_planned is None:
            self._T_planned = self.nominal.forward_matrix(self._setpoint)
        return self._T_planned

    def stop(self) -> None:
        """Controlled stop on the path at the motion's own deceleration; drops a queued motion.

        The motion then reports phase "stopped" once the set-point has come to rest.
        """
        self._queued = None
        motion = self._motion
        if motion is None or self._phase in ("stopping", "stopped"):
            return
        if isinstance(motion, PathMotion):
            motion.stop()
        else:
            motion.profile = motion.profile.stopped_at(self._now() - self._motion_start_s)
        self._set_phase("stopping")

    def add_correction(self, delta: Pose) -> None:
        """Add a correction to the set-point, as the RSI interface allows each cycle (Bath 5.1).

        ``delta`` is in the base frame: its translation is added to the flange
        position and its rotation applied about the flange point. Corrections
        accumulate (the effect is integral, Bath 5.1) on top of the programmed
        path until a motion ends or a new one starts from the corrected
        set-point. Raises `ValueError` above 1 mm / 2 mrad per call, and
        `KinematicsError` if the corrected set-point at rest is out of reach.
        """
        if not isinstance(delta, Pose):
            raise TypeError(f"correction must be a Pose, got {delta!r}")
        dp, dR = delta.position, delta.rotation_matrix
        length, angle = float(np.linalg.norm(dp)), _angle(dR)
        if length > MAX_CORRECTION_M or angle > MAX_CORRECTION_RAD:
            raise ValueError(
                f"set-point correction of {length * 1e3:.3f} mm / {angle * 1e3:.3f} mrad exceeds "
                f"the {MAX_CORRECTION_M * 1e3:g} mm / {MAX_CORRECTION_RAD * 1e3:g} mrad that one "
                "cycle may add"
            )
        p, R = self._correction_p + dp, dR @ self._correction_R
        if self._motion is None:
            T = _corrected(self.nominal.forward_matrix(self._hold), p, R)
            self._solve(T, self._hold_config)  # raises if out of reach or beyond a limit
        self._correction_p, self._correction_R = p, R
        self._correction_changed = True
        self._quiescent = False

    def set_payload(self, mass_kg: float, com_flange_m: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """The tool's mass (kg) and centre of mass in the flange frame (m), RAPID loaddata."""
        com = np.array(com_flange_m, dtype=float)
        if not (math.isfinite(mass_kg) and mass_kg >= 0.0) or com.shape != (3,):
            raise ValueError(
                f"payload needs mass_kg ≥ 0 and a centre of mass (x, y, z) in m, "
                f"got {mass_kg}, {com.tolist()}"
            )
        self._payload_mass, self._payload_com = float(mass_kg), com
        self._quiescent = False

    def set_external_wrench(
        self, force_N: ArrayLike, torque_Nm: ArrayLike = (0.0, 0.0, 0.0)
    ) -> None:
        """External force (N) and torque (N·m) on the flange, about its origin, base frame.

        The simulated world sets it from hanging loads, a docked module dragged
        through its friction, or the drill's process forces.
        """
        force, torque = np.asarray(force_N, dtype=float), np.asarray(torque_Nm, dtype=float)
        if force.shape != (3,) or torque.shape != (3,):
            raise ValueError(
                f"external wrench needs two 3-vectors, got {force.tolist()}, {torque.tolist()}"
            )
        wrench = np.concatenate([force, torque])
        if not np.all(np.isfinite(wrench)):
            raise ValueError(f"external wrench must be finite, got {wrench.tolist()}")
        if not np.array_equal(wrench, self._external_wrench):
            self._external_wrench = wrench
            self._has_wrench = bool(wrench.any())
            self._quiescent = False

    def soft_servo(self, softness_percent: Mapping[int, float]) -> None:
        """SoftAct: make axes compliant, ``{axis 1..6: softness 0..100 %}``, e.g. ``{1: 70}``.

        0 % is the stiff servo, 100 % the softest. Every axis reaches its new
        softness 0.5 s later (thesis app. A: "takes 0.5 s to activate fully").
        Gravity and the payload stay compensated; an external wrench displaces
        the soft axes' motors, which the encoders see, with a compliance growing
        linearly with softness to 1/(ratio·k_gearbox) at 100 %.
        """
        target = self._softness_target.copy()
        for axis, value in softness_percent.items():
            if axis not in range(1, 7):
                raise ValueError(f"soft servo axis must be 1..6, got {axis!r}")
            if not 0.0 <= value <= 100.0:
                raise ValueError(
                    f"soft servo softness must be 0..100 %, got {value} on axis {axis}"
                )
            target[axis - 1] = value
        self._set_softness_target(target)

    def _set_softness_target(self, target: NDArray[np.float64]) -> None:
        """Every axis reaches its new softness together, after the ramp time (0.5 s)."""
        self._soft_rate = np.abs(target - self._softness) / self.params.soft_servo_ramp_s
        self._softness_target = target
        self._soft_ramping = True
        self._quiescent = False

    def soft_servo_off(self) -> None:
        """SoftDeact: all axes back to the stiff servo, ramped over 0.5 s."""
        self._set_softness_target(np.zeros(6))

    # -- simulation ---------------------------------------------------------------------
    def step(self, dt_s: float = TICK_S) -> None:
        """Advance simulated time by ``dt_s`` (any length): the controller ticks every 4 ms."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be a finite time ≥ 0, got {dt_s}")
        # Integer nanoseconds: the tick count never drifts from the clock over long runs.
        self._time_ns += round(dt_s * 1e9)
        while (self._ticks + 1) * _TICK_NS <= self._time_ns:
            self._ticks += 1
            self._tick()

    def _now(self) -> float:
        return self._ticks * TICK_S

    def _tick(self) -> None:
        u = self._next_setpoint()
        if self._quiescent and u is self._setpoint:
            return
        self._setpoint = u
        self._reported = None
        motor = self._stiction.update(u, self._servo.update(u))
        # Soft servo: the load displaces the motors (the encoders see it) and, the gear teeth
        # held on their loaded flank, the arm by as much: past the backlash and stick-slip.
        self._motor = motor + self._soft_deflection
        self._transmission.update(motor)
        ramping = self._ramp_softness()
        at_rest = self._motion is None
        change = self._statics(measure_change=at_rest)
        if (
            self._phase == "settling"
            and self._servo.quiet(FINE_BAND_RAD, FINE_RATE_RAD_S)
            and not self._stiction.holding(FINE_BAND_RAD)
        ):
            self._set_phase("done")
        self._quiescent = (
            at_rest
            and not ramping
            and change < _QUIET_RAD
            and self._servo.quiet(_QUIET_RAD, _QUIET_RAD)
            and not self._stiction.holding(FINE_BAND_RAD)
        )

    def _next_setpoint(self) -> NDArray[np.float64]:
        """The interpolator: this tick's set-point (the same object when unchanged)."""
        motion = self._motion
        if motion is None:
            if not (self._correction_changed or self._realtime_changed):
                return self._setpoint
            self._correction_changed = self._realtime_changed = False
            u = self._corrected_setpoint(None, self._hold, self._hold_config)
            return u if u is not None else self._fault_stop()
        self._realtime_changed = False
        if isinstance(motion, PathMotion):
            return self._next_path_setpoint(motion)
        t = self._now() - self._motion_start_s
        s, _ = motion.profile.at(t)
        if isinstance(motion, LinearMotion):
            u = self._corrected_setpoint(motion.pose_at(s), None, motion.config)
        else:
            assert isinstance(motion, JointMotion)
            q = motion.joints_at(s)
            corrected = self._correction_R is not _IDENTITY3 or self._correction_p is not _ZERO3
            config = self.nominal.configuration(q) if corrected else self._hold_config
            u = self._corrected_setpoint(None, q, config)
        if u is None:
            return self._fault_stop()
        self._progress = s
        if (
            self._phase == "moving"
            and motion.zone_m > 0.0
            and motion.remaining_m(s) <= motion.zone_m
        ):
            self._set_phase("done")
        if t >= motion.profile.duration_s:
            self._arrive(u)
        return u

    def _next_path_setpoint(self, motion: PathMotion) -> NDArray[np.float64]:
        s = motion.advance(TICK_S, self._override)
        u = self._corrected_setpoint(motion.flange_at(s), None, motion.config)  # type: ignore[arg-type]
        if u is None:
            return self._fault_stop()
        self._progress = s / motion.length_m
        if motion.finished:
            self._arrive(u)
        return u

    def _corrected_setpoint(
        self,
        T_path: NDArray[np.float64] | None,
        q_path: NDArray[np.float64] | None,
        config: Configuration,
    ) -> NDArray[np.float64] | None:
        """Path point plus the summed correction and the realtime offset, as axis angles;
        None if it cannot be reached."""
        corrected = self._correction_R is not _IDENTITY3 or self._correction_p is not _ZERO3
        realtime = self._realtime_R is not _IDENTITY3 or self._realtime_p is not _ZERO3
        self._T_planned = T_path
        if q_path is not None and not corrected and not realtime:
            return q_path
        if T_path is None:
            assert q_path is not None, "a set-point needs a path pose or path joints"
            T_path = self.nominal.forward_matrix(q_path)
        if corrected:
            T_path = _corrected(T_path, self._correction_p, self._correction_R)
        self._T_planned = T_path
        if realtime:
            T_path = _corrected(T_path, self._realtime_p, self._realtime_R)
        try:
            return self._solve(T_path, config)
        except KinematicsError as exc:
            self._fault = f"set-point correction stopped the robot: {exc}"
            return None

    def _solve(self, T: NDArray[np.float64], config: Configuration) -> NDArray[np.float64]:
        q = self.nominal.inverse_near(T, config, self._setpoint)
        if q is None:
            raise UnreachableError(
                f"the set-point {np.round(T[:3, 3], 4).tolist()} m is out of the "
                f"{self.nominal.name}'s reach in configuration {config}"
            )
        if not self.nominal.within_limits(q):
            self.nominal.check_limits(q)
        return q

    def _arrive(self, u: NDArray[np.float64]) -> None:
        """The set-point has reached the end of the motion (or of its stop)."""
        motion = self._motion
        assert motion is not None
        self._motion = None
        self._hold = self._planned_joints(u)
        self._hold_config = self.nominal.configuration(self._hold)
        self._correction_p, self._correction_R = _ZERO3, _IDENTITY3
        if self._phase == "stopping":
            self._set_phase("stopped")
        elif self._phase == "moving":
            self._set_phase("done" if motion.zone_m > 0.0 else "settling")
        queued, self._queued = self._queued, None
        if queued is not None:
            if not np.allclose(queued.q_start, u, atol=1e-12) and queued.replan is not None:
                try:
                    queued = queued.replan(u)
                except KinematicsError as exc:
                    self._fault = f"queued motion refused after corrections: {exc}"
                    return
            self._start(queued)

    def _fault_stop(self) -> NDArray[np.float64]:
        """The controller's error stop: hold the last set-point, drop the motion."""
        self._motion = None
        self._queued = None
        self._hold = self._planned_joints(self._setpoint)
        self._hold_config = self.nominal.configuration(self._hold)
        self._correction_p, self._correction_R = _ZERO3, _IDENTITY3
        self._set_phase("stopped")
        return self._setpoint

    def _accept(self, plan: Callable[[NDArray[np.float64]], Motion]) -> None:
        """Plan a commanded motion now (so that errors surface now) and start or queue it."""
        motion = self._motion
        if motion is not None:
            # A fly-by (zone) motion lets the next one queue, as the S4 reads ahead; a fine
            # point or a stop does not.
            zone = motion.zone_m > 0.0 and self._phase in ("moving", "done")
            if not zone or self._queued is not None:
                raise RobotBusyError(
                    f"the robot is executing a {motion.kind} ({100 * self._progress:.0f} % of "
                    "the way); wait until it is done or stop() it"
                )
            queued = plan(motion.q_end)
            queued.replan = plan
            self._queued = queued
            return
        new = plan(self._planned_joints(self._setpoint).copy())
        new.replan = plan
        self._start(new)

    def _planned_joints(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The axis set-point ``u`` without the realtime offset (u itself when there is none)."""
        if self._realtime_R is _IDENTITY3 and self._realtime_p is _ZERO3:
            return u
        q = self.nominal.inverse_near(
            self.planned_flange_matrix(), self.nominal.configuration(u), u
        )
        return u if q is None else q

    def _start(self, motion: Motion) -> None:
        # The new motion starts from the corrected set-point: the correction is folded in.
        self._correction_p, self._correction_R = _ZERO3, _IDENTITY3
        self._correction_changed = False
        self._fault = None
        self._motion = motion
        self._motion_start_s = self._now()
        self._progress = 0.0
        self._quiescent = False
        self._set_phase("moving", started=True)

    def _set_phase(self, phase: Phase, started: bool = False) -> None:
        self._phase = phase
        if started:
            motion = self._motion
            assert motion is not None
            self._status = MotionStatus(motion.kind, phase, 0.0, motion.target, self._now(), None)
            return
        status = self._status
        if status is None:
            return  # a fault at rest before any motion: nothing to report on
        finished = self._now() if phase in ("done", "stopped") else None
        self._status = MotionStatus(
            status.kind,
            phase,
            self._progress,
            status.target,
            status.started_s,
            finished,
            self._fault,
        )

    def _ramp_softness(self) -> bool:
        """Move the soft servo's softness toward its target; whether it is still ramping."""
        if not self._soft_ramping:
            return False
        step = self._soft_rate * TICK_S
        delta = np.clip(self._softness_target - self._softness, -step, step)
        self._softness = self._softness + delta
        self._soft_any = bool(self._softness.any())
        self._soft_ramping = not np.array_equal(self._softness, self._softness_target)
        return True

    def _statics(self, measure_change: bool = True) -> float:
        """Deflect the gearboxes under the current loads; return how much the deflection moved.

        The deflection is evaluated on the arm as it stood one tick ago (a
        fixed-point iteration that converges in a few ticks at rest, and within
        the structure's own response time in motion).
        """
        q_true = self._transmission.arm + self._soft_deflection + self._deflection
        F = self.true_arm.frames(q_true)
        self._frames = F
        tau, moment = self._gravity.torques(F)
        wrench = self._external_wrench
        soft_deflection = _ZERO6
        if self._payload_mass > 0.0 or self._has_wrench:
            J_T = self.true_arm.jacobian_from_frames(F).T
            total = wrench + payload_wrench(F, self._payload_mass, self._payload_com)
            tau = tau + J_T @ total
            p, f = F[6, :3, 3], total[:3]
            moment = moment + total[3:]
            moment[0] += p[1] * f[2] - p[2] * f[1]
            moment[1] += p[2] * f[0] - p[0] * f[2]
            if self._soft_any and self._has_wrench:
                compliance = self._softness / (
                    100.0 * self.params.soft_servo_min_ratio * self._stiffness
                )
                soft_deflection = compliance * (J_T @ wrench)
        self._soft_deflection = soft_deflection
        deflection = tau / self._stiffness
        change = float(np.abs(deflection - self._deflection).max()) if measure_change else 0.0
        self._deflection = deflection
        self._true_joints = q_true
        # The mounting tilts the whole robot about the base origin, θ = M_xy / k (small).
        k = self._mounting_stiffness
        tilt = transform_from_rotvec(np.array([moment[0] / k, moment[1] / k, 0.0]), _ZERO3)
        self._T_true = tilt @ F[6]
        return change


_IDENTITY3 = np.eye(3)
_IDENTITY3.flags.writeable = False
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


def _corrected(
    T: NDArray[np.float64], p: NDArray[np.float64], R: NDArray[np.float64]
) -> NDArray[np.float64]:
    """T with the correction applied: position + p, orientation turned by R about the flange."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + p
    out[:3, :3] = R @ T[:3, :3]
    return out


def _angle(R: NDArray[np.float64]) -> float:
    return math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0))))


def _check_zone(zone_m: float) -> float:
    if not (math.isfinite(zone_m) and zone_m >= 0.0):
        raise ValueError(f"zone_m must be ≥ 0 (0 is a fine point), got {zone_m}")
    return float(zone_m)
