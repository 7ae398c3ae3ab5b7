"""What the robot carries and touches: its mounts, the Capto chuck and what it clamps, the drill.

`EndEffector` composes the true flange (the robot's truth in world, disturbed about the
bushing while the drill feeds) with the true mounts, opens and clamps the chuck, runs the
drill's pressure foot and feed against the drill frame, records the holes, and hands every
contact's wrench to the robot: a held module's through `ContactCoupling` (implicit), the
drill's pressure foot through `WrenchCoupling`. With the milling spindle in the chuck it runs
the cutting process against the part (`devices.sim.machining`), whose force loads the robot
directly (a cutting force is no stiff contact: it needs no under-relaxation). It is driven
from outside with what it cannot know itself: the PLC's outputs, where the modules' Captos
are and the contact law of the module it holds (`devices.sim.modules.ContactLaw`). The
single-process `devices.sim.world.SimWorld` drives it directly; the robot agent drives it
from the bus. All poses are 4×4 matrices inside.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.se3 import invert_transform, rotvec_from_matrix, transform_from_rotvec
from devices.sim.drill import DrilledHole, DrillFrame, Hole, SimDrill
from devices.sim.machining import MachiningProcess, machining_spec
from devices.sim.modules import ContactLaw
from devices.sim.truth import CellTruth, SimWorldError, capto_clamping

__all__ = [
    "CAPTURE_M",
    "CAPTURE_RAD",
    "CHUCK_ACTUATION_S",
    "DRAG_LIMIT_M",
    "ROBOT_TICK_S",
    "ChuckChange",
    "ContactCoupling",
    "EndEffector",
    "RobotModel",
    "WrenchCoupling",
    "drill_frame",
]

ROBOT_TICK_S = 0.004  # the robot controller's interpolation tick (Bath 5.1)
CHUCK_ACTUATION_S = 0.3  # assumption: the pneumatic Capto chuck opens or clamps in 0.3 s
CAPTURE_M, CAPTURE_RAD = 2e-3, math.radians(1.0)  # assumption: what the Capto taper centres
DRAG_LIMIT_M = 1e-3  # a locked module deflected this far by the chuck: a collision
CLAMP_SEARCH_M = 0.05  # a Capto farther than this from the seat is not under the chuck

Event = Callable[[float, str, str], None]  # t_s, source, message


class RobotModel(Protocol):
    """What the end effector and the world need of the simulated robot (`SimRobot`)."""

    @property
    def moving(self) -> bool: ...

    @property
    def settled(self) -> bool: ...

    @property
    def joints_rad(self) -> NDArray[np.float64]: ...

    def step(self, dt_s: float) -> None: ...

    def true_flange_pose(self) -> Pose: ...

    def reported_flange_pose(self) -> Pose: ...

    def set_external_wrench(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> None: ...

    def set_payload(self, mass_kg: float, com_flange_m: ArrayLike) -> None: ...

    def stop(self) -> None: ...

    def flange_compliance(self) -> NDArray[np.float64]:
        """6×6 (v, ω) per (f, τ) of the true flange, base axes, about the flange."""
        ...

    @property
    def wrench_lag_ticks(self) -> int:
        """Ticks from `set_external_wrench` to the true flange having moved under it."""
        ...


class WrenchCoupling:
    """Hands contact wrenches to the robot under-relaxed, with a gain that tunes itself.

    A stiff contact (a sticking module, about 2 N/µm) in series with the robot's compliance
    C is two springs. Applied in the same tick as the deflection it causes, the wrench
    would make this explicit coupling oscillate and diverge once k·C > 1; passing only a
    fraction g of each change converges while g < 2 / (1 + k·C). The robot's compliance
    is not known here and grows a hundredfold under soft servo (RAPID SoftAct, thesis
    app. A). So g is at most 0.2 (τ ≈ 18 ms, the arm's structural lag); when a change comes
    back reversed and amplified by r, the loop's 1 + k·C = (1 + r)/g, and g drops at once to
    half of the deadbeat gain 1/(1 + k·C). Each calm tick doubles it again, up to 0.2: a
    one-off reversal (a module breaking away from stiction) costs a few ticks, a real
    oscillation is caught again at once. Without contact the robot is let go at once.
    """

    GAIN_MAX, GAIN_MIN = 0.2, 1e-4

    def __init__(self) -> None:
        self.applied = np.zeros(6)  # force N, torque N·m; base axes, about the flange
        self.gain = self.GAIN_MAX
        self._last_step = np.zeros(6)

    def update(self, target: NDArray[np.float64], contact: bool = True) -> NDArray[np.float64]:
        """The wrench to apply now, given the contacts' wrench ``target`` (force, torque)."""
        if not contact:  # nothing holds the robot: it is free at once
            self.applied, self._last_step = np.zeros(6), np.zeros(6)
            self.gain = self.GAIN_MAX
            return self.applied
        step = self.gain * (target - self.applied)
        last = float(self._last_step @ self._last_step)
        reverse = -float(step @ self._last_step) / last if last > 0.0 else 0.0
        if reverse > 0.5:
            new_gain = max(0.5 * self.gain / (1.0 + reverse), self.GAIN_MIN)
            step *= new_gain / self.gain
            self.gain = new_gain
        else:
            self.gain = min(2.0 * self.gain, self.GAIN_MAX)
        self.applied = self.applied + step
        self._last_step = step
        return self.applied


class ContactCoupling:
    """Couples a held module's contact with the robot's compliance implicitly, each tick.

    A module sticking on the chuck is a spring K (about 2 N/µm) in series with the robot's
    compliance C at the capto; under soft servo C grows a hundredfold (RAPID SoftAct, thesis
    app. A). A wrench handed over explicitly, one tick late, diverges once K·C > 1. Here each
    tick solves the pair together, a Newton step on the contact law: the module's wrench
    M at the pose the robot holds now, its stiffness K there, and the robot's C, give the
    wrench W at which both agree once the robot has moved under it,

        W = (I + K·C)⁻¹ · (M + K·C·W₀),

    W₀ being the wrench the robot's present pose answers to (applied ``lag`` ticks ago).
    For a linear contact and an exact C that is the series-spring equilibrium in one step,
    for any K·C; an error in C converges still, geometrically, while C is not
    underestimated by half. Friction that slides enters K as its viscous c/dt; breaking
    away or sticking changes the law, which the next tick sees. All in world axes, at the
    capto.
    """

    def __init__(self, lag_ticks: int = 1) -> None:
        if lag_ticks < 1:
            raise ValueError(f"the robot answers a wrench after ≥ 1 tick, got {lag_ticks}")
        self._history: deque[NDArray[np.float64]] = deque(
            [np.zeros(6)] * lag_ticks, maxlen=lag_ticks
        )
        self.applied = np.zeros(6)

    def update(
        self, module: NDArray[np.float64], K: NDArray[np.float64], C: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The wrench to apply now, from the module's wrench, its stiffness and the robot's C."""
        KC = K @ C
        answered = self._history[0]
        wrench = np.asarray(np.linalg.solve(np.eye(6) + KC, module + KC @ answered), np.float64)
        self._history.append(wrench)
        self.applied = wrench
        return wrench

    def release(self) -> None:
        """Nothing is held any more: the robot is let go at once."""
        for i in range(len(self._history)):
            self._history[i] = np.zeros(6)
        self.applied = np.zeros(6)


@dataclass
class _Chuck:
    """The robot's Capto chuck: closed or open, and what it clamps."""

    closed: bool = True
    target_closed: bool = True
    done_at_s: float | None = None
    holds: str | None = None  # a module id, "drill", "reflector", or None
    T_chuck_capto: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    misaligned: bool = False


@dataclass(frozen=True)
class ChuckChange:
    """What opening or closing the chuck did: what it let go of, or what it clamped."""

    released: str | None = None  # a module id, "drill" or "reflector"
    clamped: str | None = None  # a module id


def drill_frame(cell: CellDescription, truth: CellTruth) -> DrillFrame | None:
    """The cell's drill frame, with its plate and holes, where it truly stands."""
    if cell.drill_frame is None:
        return None
    f = cell.drill_frame
    assert truth.T_world_frame_capto is not None
    assert truth.T_capto_frame is not None
    return DrillFrame(
        f.id,
        truth.T_world_frame_capto,
        truth.T_capto_frame,
        [Hole(h.id, *h.position_m, h.diameter_m, h.depth_m) for h in f.holes],
        f.plate_thickness_m,
        f.plate_size_m,
    )


class EndEffector:
    """The robot's tooling in the true cell: mounts, chuck, drill, and their contacts.

    ``rng`` draws each Capto clamping's repeatability; ``event`` receives what an operator
    would notice (t, source, message).
    """

    def __init__(
        self,
        cell: CellDescription,
        truth: CellTruth,
        robot: RobotModel,
        rng: np.random.Generator,
        event: Event,
    ) -> None:
        self.cell, self.truth, self.robot = cell, truth, robot
        self._rng, self._event = rng, event
        self.frame = drill_frame(cell, truth)
        self.drill: SimDrill | None = None
        if cell.drill is not None:
            self.drill = SimDrill(seed=cell.sim.seed)
        self.machining: MachiningProcess | None = None
        if cell.spindle is not None and cell.sim.machining:
            self.machining = MachiningProcess(machining_spec(cell.sim.machining, cell.sim.seed))
        self._T_capto_tcp = truth.T_capto_tcp.matrix if truth.T_capto_tcp else None
        self._tcp_last: NDArray[np.float64] | None = None
        self._collision_reported = False
        self._M = {name: pose.matrix for name, pose in truth.T_flange_mount.items()}
        self._T_chuck_capto = truth.T_chuck_capto.matrix
        self._T_world_base = truth.T_world_base.matrix
        self._R_base_world = self._T_world_base[:3, :3].T
        self._T_capto_bushing = truth.T_capto_bushing.matrix if truth.T_capto_bushing else None
        self.chuck = _Chuck()
        self.coupling = WrenchCoupling()  # the drill's pressure foot
        self.contact = ContactCoupling(robot.wrench_lag_ticks)  # a held module
        self._held_before: NDArray[np.float64] | None = None
        self.drilled_holes: list[DrilledHole] = []
        self.T_world_flange = np.eye(4)
        self._hole_start: tuple[tuple[float, float], float, bool] | None = None  # xy, t, pressed
        self._drag_reported = False
        self.update_flange()

    # -- the chuck --------------------------------------------------------------------------
    def actuate_chuck(
        self,
        t: float,
        release: bool,
        captos: Callable[[], Mapping[str, NDArray[np.float64]]],
        reflector_on: str | None,
    ) -> ChuckChange | None:
        """The PLC's ``chuck_release`` output acts (0.3 s to open or clamp).

        ``captos()`` gives the modules' true T_world_capto, asked only when the chuck
        closes, to find the one it closes on; ``reflector_on`` is where the reflector sits
        (its adapter blocks that Capto). Returns what changed, or None.
        """
        chuck = self.chuck
        change = None
        closed_wanted = not release
        if closed_wanted != chuck.target_closed:
            chuck.target_closed = closed_wanted
            chuck.done_at_s = t + CHUCK_ACTUATION_S
            if not closed_wanted:
                change = self._opens(t)
        if chuck.done_at_s is not None and t >= chuck.done_at_s:
            chuck.done_at_s = None
            chuck.closed = chuck.target_closed
            if chuck.closed:
                change = self._closes(t, captos(), reflector_on)
        return change

    def _opens(self, t: float) -> ChuckChange:
        chuck = self.chuck
        chuck.closed, chuck.misaligned = False, False
        held, chuck.holds = chuck.holds, None
        if held == "drill":
            self._event(t, "chuck", "opened while holding the drill: the drill fell out")
            self.robot.set_payload(0.0, (0.0, 0.0, 0.0))
            if self.drill is not None:
                self.drill.travel_m = 0.0
        elif held == "spindle":
            self._event(t, "chuck", "opened while holding the spindle: the spindle fell out")
            self.robot.set_payload(0.0, (0.0, 0.0, 0.0))
        elif held == "reflector":
            self._event(t, "chuck", "opened while holding the reflector: it fell out")
        elif held is not None:
            self._event(t, "chuck", f"released {held}")
        return ChuckChange(released=held)

    def _closes(
        self, t: float, captos: Mapping[str, NDArray[np.float64]], reflector_on: str | None
    ) -> ChuckChange | None:
        """The chuck clamps on the male Capto within its capture range, if there is one."""
        T_world_seat = self.T_world_flange @ self._M["chuck"] @ self._T_chuck_capto
        best, best_error = None, (math.inf, math.inf)
        for module_id, T_world_capto in captos.items():
            if reflector_on == module_id:
                continue  # the reflector's adapter sits on that Capto
            offset = invert_transform(T_world_seat) @ T_world_capto
            error = (
                float(np.linalg.norm(offset[:3, 3])),
                float(np.linalg.norm(rotvec_from_matrix(offset[:3, :3]))),
            )
            if error[0] < best_error[0]:
                best, best_error = module_id, error
        if best is None or best_error[0] > CLAMP_SEARCH_M:
            return None  # clamped on nothing
        if best_error[0] > CAPTURE_M or best_error[1] > CAPTURE_RAD:
            self.chuck.misaligned = True
            self._event(
                t,
                "chuck",
                f"closed on the Capto of {best} misaligned by {best_error[0] * 1e3:.2f} mm "
                f"and {math.degrees(best_error[1]):.2f}°, beyond the "
                f"{CAPTURE_M * 1e3:g} mm / {math.degrees(CAPTURE_RAD):g}° it can centre: "
                "not clamped",
            )
            return None
        self.chuck.holds = best
        self.chuck.T_chuck_capto = self._T_chuck_capto @ self.repeatability()
        self._event(t, "chuck", f"clamped on {best}")
        return ChuckChange(clamped=best)

    def repeatability(self) -> NDArray[np.float64]:
        """A Capto clamping's small random offset (``sim.errors.capto_repeatability``)."""
        return capto_clamping(self.cell, self._rng)

    @property
    def holds_module(self) -> str | None:
        """The module the chuck clamps, if it clamps one."""
        holds = self.chuck.holds
        return None if holds in (None, "drill", "spindle", "reflector") else holds

    def held_capto(self) -> NDArray[np.float64]:
        """T_world_capto of the male Capto seated in the chuck (as clamped)."""
        return self.T_world_flange @ self._M["chuck"] @ self.chuck.T_chuck_capto

    def seat(self) -> NDArray[np.float64]:
        """Where the chuck holds a male Capto: as clamped if it holds one, else nominally."""
        if self.chuck.holds is not None:
            return self.held_capto()
        return self.T_world_flange @ self._M["chuck"] @ self._T_chuck_capto

    def hold_reflector(self, held: bool) -> None:
        """The operator puts the reflector's Capto in the (closed, empty) chuck, or takes it."""
        chuck = self.chuck
        if held:
            if chuck.holds is not None or not chuck.closed:
                raise SimWorldError(
                    "cannot mount the reflector in the chuck: it holds "
                    f"{chuck.holds or 'nothing and is open'}; it must be closed and empty"
                )
            chuck.holds = "reflector"
            chuck.T_chuck_capto = self._T_chuck_capto @ self.repeatability()
        elif chuck.holds == "reflector":
            chuck.holds = None

    # -- the tool -------------------------------------------------------------------------------
    def mount_tool(self, t: float, tool: str | None) -> None:
        """The operator puts the drill or the spindle in the (closed, empty) chuck, or takes
        the tool out."""
        chuck = self.chuck
        if tool is None:
            if chuck.holds in ("drill", "spindle"):
                held, chuck.holds = chuck.holds, None
                self.robot.set_payload(0.0, (0.0, 0.0, 0.0))
                self._event(t, "operator", f"{held} taken out of the chuck")
            return
        spec = {"drill": self.cell.drill, "spindle": self.cell.spindle}.get(tool)
        if spec is None or (tool == "drill" and self.drill is None):
            tools = [name for name in ("drill", "spindle") if getattr(self.cell, name)]
            raise SimWorldError(
                f"no tool {tool!r} in cell {self.cell.id!r}; tools: {', '.join(tools) or 'none'}"
            )
        if chuck.holds is not None:
            raise SimWorldError(f"cannot mount the {tool}: the chuck holds {chuck.holds}")
        if not chuck.target_closed:
            raise SimWorldError(
                f"cannot mount the {tool}: the PLC holds the chuck open (chuck_release); "
                f"switch it off so that the chuck clamps the {tool}"
            )
        chuck.holds, chuck.closed, chuck.target_closed = tool, True, True
        chuck.T_chuck_capto = self._T_chuck_capto @ self.repeatability()
        T_flange_capto = self._M["chuck"] @ chuck.T_chuck_capto
        com = T_flange_capto[:3, :3] @ np.asarray(spec.com_m) + T_flange_capto[:3, 3]
        self.robot.set_payload(spec.mass_kg, com)
        self._tcp_last = None
        self.update_flange()
        self._event(t, "operator", f"{tool} mounted in the chuck")

    @property
    def tool(self) -> str | None:
        return self.chuck.holds if self.chuck.holds in ("drill", "spindle") else None

    # -- the flange -----------------------------------------------------------------------------
    def update_flange(self) -> None:
        """T_world_flange from the robot's truth, disturbed about the bushing while drilling."""
        T_world_flange = self._T_world_base @ self.robot.true_flange_pose().matrix
        if self.chuck.holds == "drill" and self.drill is not None:
            d = self.drill.disturbance
            if d.any():
                T_flange_bushing = self._T_flange_bushing()
                T_world_flange = (
                    T_world_flange
                    @ T_flange_bushing
                    @ transform_from_rotvec(d[3:], d[:3])
                    @ invert_transform(T_flange_bushing)
                )
        self.T_world_flange = T_world_flange

    def _T_flange_bushing(self) -> NDArray[np.float64]:
        assert self._T_capto_bushing is not None
        return self._M["chuck"] @ self.chuck.T_chuck_capto @ self._T_capto_bushing

    def mount_matrix(self, mount: str) -> NDArray[np.float64]:
        """T_world_<mount> for c1, c2 or chuck (the chuck's face)."""
        return self.T_world_flange @ self._M[mount]

    # -- contacts -------------------------------------------------------------------------------
    def apply_loads(
        self, t: float, module: ContactLaw | None, spindle_on: bool, feed_on: bool
    ) -> None:
        """One tick of contacts: the held module's (implicit) and the drill's; to the robot."""
        R = self._R_base_world
        p_flange = self.T_world_flange[:3, 3]
        on_module = np.zeros(6)  # base axes, about the flange
        if module is not None and self.chuck.holds == module.module:
            f, tau, at = self._module_tick(t, module)
            on_module = np.concatenate([R @ f, R @ (tau + np.cross(at - p_flange, f))])
        else:
            self._held_before = None
            self.contact.release()
        foot, contact = np.zeros(6), False
        if self.chuck.holds == "drill" and self.drill is not None:
            f, at = self._drill_tick(t, spindle_on, feed_on)
            foot = np.concatenate([R @ f, R @ np.cross(at - p_flange, f)])
            contact = self.drill.compression_m > 0.0
        applied = self.coupling.update(foot, contact) + on_module
        if self.chuck.holds == "spindle":
            f, at = self._cutting_tick(t, spindle_on)
            applied = applied + np.concatenate([R @ f, R @ np.cross(at - p_flange, f)])
        self.robot.set_external_wrench(applied[:3], applied[3:])

    def T_world_tcp(self) -> NDArray[np.float64]:
        """The cutter's tip with the spindle in the chuck (z along the tool axis)."""
        assert self._T_capto_tcp is not None
        return self.T_world_flange @ self._M["chuck"] @ self.chuck.T_chuck_capto @ self._T_capto_tcp

    def _cutting_tick(
        self, t: float, spindle_on: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Step the cutting process: the force on the cutter (world) and where it acts."""
        T = self.T_world_tcp()
        tip = T[:3, 3]
        assert self._T_capto_tcp is not None  # as T_world_tcp asserts
        # The feed is what the motors drive (the encoders' side of the gearboxes), not the
        # deflecting tip: a quasi-static arm fed back its own deflection rate would diverge.
        driven = self._T_world_base @ self.robot.reported_flange_pose().matrix
        driven_tip = (driven @ self._M["chuck"] @ self.chuck.T_chuck_capto @ self._T_capto_tcp)[
            :3, 3
        ]
        last, self._tcp_last = self._tcp_last, driven_tip
        velocity = np.zeros(3) if last is None else (driven_tip - last) / ROBOT_TICK_S
        if self.machining is None:
            return np.zeros(3), tip
        force, at = self.machining.step(T, velocity, spindle_on)
        engaged = self.machining.last.radial_m > 0.0 and self.machining.last.removed_m3 > 0.0
        if engaged and not spindle_on and not self._collision_reported:
            self._collision_reported = True
            self.robot.stop()
            self._event(
                t, "spindle", "the cutter met the part with the spindle off: collision stop"
            )
        elif not engaged:
            self._collision_reported = False
        return force, at

    def _module_tick(
        self, t: float, law: ContactLaw
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The held module's wrench, solved with the robot's compliance (`ContactCoupling`).

        Returns the force and torque on the chuck (world axes) and where they act."""
        held = self.held_capto()
        before = self._held_before if self._held_before is not None else held
        velocity = (law.offset(held) - law.offset(before)) / ROBOT_TICK_S
        self._held_before = held
        self._check_drag(t, law, held)
        wrench = self.contact.update(
            law.wrench(held, velocity),
            law.stiffness_matrix(ROBOT_TICK_S),
            self._compliance_at(held[:3, 3]),
        )
        return wrench[:3], wrench[3:], held[:3, 3]

    def _compliance_at(self, point: NDArray[np.float64]) -> NDArray[np.float64]:
        """The robot's compliance at ``point`` (world axes): (v, ω) per (f, τ) there."""
        R = self._T_world_base[:3, :3]
        C_flange = self.robot.flange_compliance()
        C = np.empty((6, 6))
        for i in (0, 3):
            for j in (0, 3):
                C[i : i + 3, j : j + 3] = R @ C_flange[i : i + 3, j : j + 3] @ R.T
        r = point - self.T_world_flange[:3, 3]
        A = np.eye(6)  # flange twist to the point's: v_P = v + ω × r
        A[:3, 3:] = -_skew(r)
        return A @ C @ A.T

    def _check_drag(self, t: float, module: ContactLaw, held: NDArray[np.float64]) -> None:
        if not (module.locked or module.at_end_stop):
            return
        deflection = module.deflection_m(held)
        if deflection > DRAG_LIMIT_M and not self._drag_reported:
            self._drag_reported = True
            self.robot.stop()
            what = "locked module" if module.locked else "module against its end stop,"
            self._event(
                t,
                "robot",
                f"dragging {what} {module.module} ({deflection * 1e3:.1f} mm off its rest): "
                "collision stop",
            )
        elif deflection <= DRAG_LIMIT_M:
            self._drag_reported = False

    def _drill_tick(
        self, t: float, spindle_on: bool, feed_on: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Step the drill: pressure foot, feed, hole records. Returns the foot's force."""
        drill, frame = self.drill, self.frame
        assert drill is not None
        T_world_bushing = self.T_world_flange @ self._T_flange_bushing()
        tip = T_world_bushing[:3, 3]
        compression = 0.0
        if frame is not None:
            tip_frame = frame.to_frame(tip)
            if frame.on_plate(tip_frame[:2]):
                compression = max(float(tip_frame[2]), 0.0)
        if compression > drill.params.foot_stroke_m and self.robot.moving:
            self.robot.stop()
            self._event(t, "drill", "the bushing bottomed out on the plate: collision stop")
        was_feeding, was_deep = drill.feeding, drill.depth_reached
        if frame is not None and not was_feeding and feed_on:
            hole = frame.nearest_hole(tuple(frame.to_frame(tip)[:2]))
            drill.depth_m = hole.depth_m if hole is not None else frame.plate_thickness_m
        drill.step(ROBOT_TICK_S, spindle_on=spindle_on, feed_on=feed_on, compression_m=compression)
        if frame is not None:
            true_tip = tip + T_world_bushing[:3, :3] @ drill.tip_offset()
            x, y = (float(v) for v in frame.to_frame(true_tip)[:2])
            if drill.feeding and not was_feeding:
                self._hole_start = ((x, y), t, drill.pre_pressure)
            if self._hole_start is not None and (
                (drill.depth_reached and not was_deep) or (was_feeding and not drill.feeding)
            ):
                self._record_hole(frame, (x, y), t)
        force = -drill.foot_force_N(compression) * T_world_bushing[:3, 2]
        return force, tip

    def _record_hole(self, frame: DrillFrame, exit_xy: tuple[float, float], t: float) -> None:
        assert self._hole_start is not None
        assert self.drill is not None
        entry, t_start, pressed = self._hole_start
        planned = frame.nearest_hole(entry)
        record = DrilledHole(
            hole_id=planned.id if planned else None,
            planned_xy_m=(planned.x_m, planned.y_m) if planned else None,
            entry_xy_m=entry,
            exit_xy_m=exit_xy,
            pre_pressure=pressed,
            t_start_s=t_start,
            t_end_s=t,
            through=self.drill.depth_reached,
            frame=frame.id,
        )
        self.drilled_holes.append(record)
        error = record.position_error_m
        self._event(
            t,
            "drill",
            f"drilled {record.hole_id or 'a hole off the plan'}"
            + (f", {error * 1e3:.3f} mm from its planned position" if error is not None else ""),
        )
        self._hole_start = None

    # -- sensors and truth ----------------------------------------------------------------------
    def sensors(self) -> dict[str, bool]:
        """The end effector's sensors as wired to the PLC's inputs."""
        chuck = self.chuck
        drill = self.drill if chuck.holds == "drill" else None
        return {
            "chuck_clamped": chuck.closed and chuck.holds is not None and not chuck.misaligned,
            "pre_pressure": drill is not None and drill.pre_pressure,
            "depth_reached": drill is not None and drill.depth_reached,
        }

    def bodies(self) -> dict[str, NDArray[np.float64]]:
        """True T_world_<body> of what the robot carries, by the bus's body names.

        ``flange``, ``c1``, ``c2``, ``chuck`` (its face), ``chuck.capto`` (the seat of a
        male Capto, as clamped when it holds one) and, with the drill in the chuck,
        ``bushing``, with the spindle ``tcp`` (the cutter's tip).
        """
        flange = self.T_world_flange
        poses = {"flange": flange, "chuck.capto": self.seat()}
        for mount, M in self._M.items():
            poses[mount] = flange @ M
        if self.chuck.holds == "drill" and self._T_capto_bushing is not None:
            poses["bushing"] = flange @ self._T_flange_bushing()
        if self.chuck.holds == "spindle" and self._T_capto_tcp is not None:
            poses["tcp"] = self.T_world_tcp()
        return poses


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
