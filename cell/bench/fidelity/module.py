"""Thesis 8.2 on the simulated cell: reconfigure a hexapod to ±50 µm / ±0.0005 rad in 10 s.

The sequence of fig. 8.6, driven with `cell.compensation` on the whole simulated cell (the
IRB4400 with its errors, the LTD800 with its noise, the PLC's interlocks, the module's
friction and compliance), with only what the controller may know: the cell description's
nominal relations and what the tracker measures. As in the thesis the frames are reflector
frames (table 6.1): ``ext`` is the reflector on the module's Capto, ``c2`` the reflector on
the robot's C2 mount.

1. chuck calibration, thesis 6.4: probe the module, dock on it through the nominal relation,
   let it relax onto the chuck (unlock, lock: a locked module clamped off-centre is
   deflected), measure c2 while docked, undock, probe the unmoved module again:
   T_c2_ext = (T_world_c2)⁻¹ · T_world_ext (eq. 6.19);
2. dock through the calibrated relation (fig. 8.6b-c), unlock;
3. adjust to the reference with the compensation, timed from the first measurement (fig. 8.1);
4. lock, release, retreat (fig. 8.6f).

The truth the simulation knows scores the result: where the module's Capto really is,
against the reference, docked and after the release (its spring-back).
"""

from __future__ import annotations

from dataclasses import dataclass

from cell.celldesc import CellDescription, load_cell
from cell.compensation import CompensationLoop, LoopConfig, LoopStatus
from cell.geometry import Pose, PoseError, mean_pose, pose_error
from cell.pose_model import PoseModel
from devices.sim.robot import SimRobot
from devices.sim.world import ROBOT_TICK_S, SimWorld

__all__ = [
    "ExperimentError",
    "PositioningResult",
    "hexapod_positioning",
    "measure",
    "settle",
]

MOVE_SPEED_MPS = 0.02
WINDOW_S = 0.5  # measurement window per iteration (a mean of poses, thesis 3.2.5)
RECONFIGURATION = Pose.from_euler_zyx([0.003, -0.002, 0.001], 0.005, 0.0, 0.0)
"""The module's move: 3, −2, 1 mm and 5 mrad (0.29°) about its Capto axis, as fig. 8.1's."""


class ExperimentError(RuntimeError):
    """The simulated procedure could not be carried out; the message says where."""


def _robot(world: SimWorld) -> SimRobot:
    """The simulated IRB4400 that `SimWorld.from_cell` builds."""
    robot = world.robot
    assert isinstance(robot, SimRobot)
    return robot


def _nominal(pose: PoseModel | None, key: str) -> Pose:
    if pose is None:
        raise ExperimentError(f"the cell description gives no {key}")
    return pose.to_pose()


def settle(world: SimWorld, timeout_s: float = 30.0) -> None:
    """Step until the robot's motion is done and it has settled at its fine point."""
    robot = _robot(world)
    if not world.run_until(lambda w: not robot.moving and robot.settled, timeout_s):
        raise ExperimentError(f"the robot did not settle within {timeout_s} s")


def measure(world: SimWorld, window_s: float = WINDOW_S, timeout_s: float = 10.0) -> Pose:
    """The mean of the tracker's poses over ``window_s``, from its next good reading on."""
    world.take_readings()
    end = world.t_s + timeout_s
    while not any(r.ok for r in world.take_readings()):
        if world.t_s >= end:
            reason = world.latest_reading.reason if world.latest_reading else "no reading"
            raise ExperimentError(f"the tracker did not measure within {timeout_s} s: {reason}")
        world.step(ROBOT_TICK_S)
    world.step(window_s)
    readings = world.take_readings()
    poses = [r.pose for r in readings if r.ok and r.pose is not None]
    if len(poses) < len(readings):
        raise ExperimentError("the tracker lost the reflector while measuring")
    return mean_pose(poses)


@dataclass(frozen=True)
class PositioningResult:
    """Fig. 8.1 on the simulated cell, with the truth the thesis could not see."""

    status: LoopStatus
    iterations: int
    adjust_s: float  # from the first measurement after unlocking to convergence
    measured: PoseError  # the loop's last ε_p, ε_r
    truth_adjusted: PoseError  # the true Capto (as ext) against the reference, docked
    truth_released: PoseError  # the same after lock, release and retreat (spring-back)
    dock_truth_offsets_m: tuple[float, ...]  # chuck-to-Capto misalignment at each clamping


def _compensate(
    world: SimWorld,
    reference: Pose,
    T_world_base: Pose,
    T_flange_point: Pose,
    T_reflector_point: Pose,
    config: LoopConfig,
) -> tuple[CompensationLoop, float]:
    """Run S = B·L⁻¹·R to ``reference``; returns the loop and its duration (s)."""
    loop = CompensationLoop(reference, config)
    robot = _robot(world)
    start = world.t_s
    while True:
        L = measure(world) @ T_reflector_point
        R = T_world_base @ robot.reported_flange_pose() @ T_flange_point
        iteration = loop.update(L, R, world.t_s - start)
        if iteration.steer is None:
            return loop, world.t_s - start
        command = T_world_base.inv() @ iteration.steer @ T_flange_point.inv()
        robot.move_l(command, MOVE_SPEED_MPS)
        settle(world)


def _set(world: SimWorld, outputs: dict[str, bool], until: str, value: bool) -> None:
    world.plc.request_outputs(outputs)
    if not world.run_until(lambda w: w.plc.process_image().inputs[until] is value, 2.0):
        raise ExperimentError(f"{until} did not become {value} after {outputs}")


def hexapod_positioning(seed: int = 0, module: str = "hexapod-1") -> PositioningResult:
    """Calibrate the chuck, dock, unlock, adjust by `RECONFIGURATION`, lock, release."""
    base_cell = load_cell()
    cell: CellDescription = base_cell.model_copy(
        update={"sim": base_cell.sim.model_copy(update={"seed": seed})}
    )
    world = SimWorld.from_cell(cell)
    nominal = cell.robot.mounts
    T_world_base = _nominal(cell.robot.base, "robot.base")  # the loop absorbs its error
    adapter = _nominal(cell.tracker.reflector_adapter, "tracker.reflector_adapter")
    T_flange_c2r = nominal["c2"].to_pose() @ adapter
    T_chuck_capto = _nominal(cell.robot.chuck_capto, "robot.chuck_capto")
    T_flange_ext = nominal["chuck"].to_pose() @ T_chuck_capto @ adapter
    config = LoopConfig(timeout_s=30.0)

    def dock(T_c2r_ext: Pose) -> float:
        """Open, go above and onto the probed Capto, align by compensation, clamp."""
        T_flange_ext = T_flange_c2r @ T_c2r_ext
        world.mount_reflector("c2")
        _set(world, {"chuck_release": True}, "chuck_clamped", False)
        world.step(0.4)
        seated = T_world_base.inv() @ T_world_ext @ T_flange_ext.inv()
        for target in (Pose.from_translation([0.0, 0.0, 0.05]) @ seated, seated):
            _robot(world).move_l(target, 0.1)  # above the Capto, then onto it, uncompensated
            settle(world)
        loop, _ = _compensate(world, T_world_ext, T_world_base, T_flange_ext, T_c2r_ext, config)
        if loop.status is not LoopStatus.CONVERGED:
            raise ExperimentError(f"docking alignment failed: {loop.iterations[-1].reason}")
        seat = world.body_poses()["robot/chuck"] @ world.truth.T_chuck_capto
        offset = pose_error(seat, world.modules[module].T_world_capto).position_m
        _set(world, {"chuck_release": False}, "chuck_clamped", True)
        return offset

    def undock() -> None:
        _set(world, {"chuck_release": True}, "chuck_clamped", False)
        world.step(0.4)
        robot = _robot(world)
        robot.move_l(Pose.from_translation([0.0, 0.0, 0.05]) @ robot.reported_flange_pose(), 0.05)
        settle(world)

    def probe() -> Pose:
        world.mount_reflector(module)
        return measure(world)

    # 1. calibrate the chuck (thesis 6.4)
    T_world_ext = probe()
    offsets = [dock(T_flange_c2r.inv() @ T_flange_ext)]  # through the nominal relation
    _set(world, {f"unlock.{module}": True}, f"locked.{module}", False)  # it relaxes
    _set(world, {f"unlock.{module}": False}, f"locked.{module}", True)
    T_world_c2r = measure(world)
    undock()
    T_world_ext = probe()  # the unmoved module
    T_c2r_ext = T_world_c2r.inv() @ T_world_ext
    T_flange_ext = T_flange_c2r @ T_c2r_ext
    # 2. dock through the calibrated relation
    offsets.append(dock(T_c2r_ext))
    # 3. unlock and adjust
    _set(world, {f"unlock.{module}": True}, f"locked.{module}", False)
    reference = T_world_ext @ RECONFIGURATION
    loop, adjust_s = _compensate(world, reference, T_world_base, T_flange_ext, T_c2r_ext, config)
    last = loop.iterations[-1]

    def truth() -> PoseError:
        T_world_ext_true = world.modules[module].T_world_capto @ world.truth.T_capto_reflector
        return pose_error(reference, T_world_ext_true)

    adjusted = truth()
    # 4. lock, release, retreat
    _set(world, {f"unlock.{module}": False}, f"locked.{module}", True)
    undock()
    return PositioningResult(
        status=loop.status,
        iterations=len(loop.iterations),
        adjust_s=adjust_s,
        measured=PoseError(last.position_error_m, last.rotation_error_rad),
        truth_adjusted=adjusted,
        truth_released=truth(),
        dock_truth_offsets_m=tuple(offsets),
    )
