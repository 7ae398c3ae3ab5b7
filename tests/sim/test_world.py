"""The simulated world: truth, reflector and beam, docking through the PLC, drilling, faults.

The robot here is a kinematic test double (`robot_double.KinematicRobot`): the world is
tested for what it composes, not for the robot's own error model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from robot_double import KinematicRobot

from cell.celldesc import CellDescription, OccluderSpec, load_cell
from cell.geometry import Pose, pose_error
from cell.pose_model import PoseModel
from devices.sim.plc import InterlockError
from devices.sim.tracker import TrackerStatus
from devices.sim.world import (
    CHUCK_ACTUATION_S,
    READY_T_BASE_FLANGE,
    CellTruth,
    SimWorld,
    SimWorldError,
    WrenchCoupling,
    resolve_truth,
)

CELL = load_cell()


def flange_at(world: SimWorld, T_world_capto: Pose, standoff_m: float = 0.0) -> Pose:
    """T_base_flange that seats the chuck on ``T_world_capto`` (true relations), backed off."""
    t = world.truth
    T_world_flange = (
        T_world_capto @ t.T_chuck_capto.inv() @ t.T_flange_mount["chuck"].inv()
    ) @ Pose.from_translation([0.0, 0.0, -standoff_m])
    return t.T_world_base.inv() @ T_world_flange


def bushing_at(world: SimWorld, hole_id: str, press_m: float) -> Pose:
    """T_base_flange that puts the true bushing tip on a hole, ``press_m`` into the plate."""
    t, frame = world.truth, world.frame
    assert frame is not None
    assert t.T_capto_bushing is not None
    hole = next(h for h in frame.holes if h.id == hole_id)
    R = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])  # x to the tracker
    p = frame.T_world_frame.apply([hole.x_m, hole.y_m, press_m])
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, p
    T_flange_bushing = t.T_flange_mount["chuck"] @ t.T_chuck_capto @ t.T_capto_bushing
    return t.T_world_base.inv() @ Pose.from_matrix(m) @ T_flange_bushing.inv()


def flange_at_truth(truth: CellTruth, module: str, standoff_m: float) -> Pose:
    """T_base_flange over a module's true Capto, backed off along the tool axis."""
    return (
        truth.T_world_base.inv()
        @ truth.T_world_module_capto[module]
        @ truth.T_chuck_capto.inv()
        @ truth.T_flange_mount["chuck"].inv()
        @ Pose.from_translation([0.0, 0.0, -standoff_m])
    )


def make_world(cell: CellDescription = CELL, module: str = "hexapod-1") -> SimWorld:
    return SimWorld(cell, KinematicRobot(flange_at_truth(resolve_truth(cell), module, 0.1)))


def move(world: SimWorld, T_base_flange: Pose, speed_mps: float = 0.05) -> None:
    world.robot.move_l(T_base_flange, speed_mps)
    assert world.run_until(lambda w: not w.robot.moving, 30.0)
    assert world.robot.stops == 0, [e.message for e in world.events]


def drill_over(world: SimWorld, hole_id: str, press_m: float) -> None:
    """Lift the drill clear, go over the hole, then down onto it slowly."""
    above = bushing_at(world, hole_id, press_m=-0.05)
    lifted = world.robot.reported_flange_pose()
    move(world, Pose.from_translation([0.0, 0.0, 0.3]) @ lifted)
    move(world, Pose.from_translation([0.0, 0.0, 0.3]) @ above)
    move(world, above)
    move(world, bushing_at(world, hole_id, press_m), speed_mps=0.005)


def set_outputs(world: SimWorld, outputs: dict[str, bool], settle_s: float = 0.05) -> None:
    world.plc.request_outputs(outputs)
    world.step(settle_s)


def test_the_truth_differs_from_the_nominal_cell_by_realistic_amounts() -> None:
    truth = resolve_truth(CELL)
    base = pose_error(truth.T_world_base, CELL.robot.base.to_pose())
    assert 0.5e-3 < base.position_m < 25e-3
    assert 0.2e-3 < base.rotation_rad < 15e-3
    c2 = pose_error(truth.T_flange_mount["c2"], CELL.robot.mounts["c2"].to_pose())
    assert 20e-6 < c2.position_m < 1.5e-3
    module = pose_error(truth.T_world_module_capto["pogo-1"], CELL.modules[1].capto.to_pose())
    assert 0.1e-3 < module.position_m < 5e-3
    again = resolve_truth(CELL)
    assert truth.T_world_base.isclose(again.T_world_base, 0.0, 0.0)
    other = resolve_truth(CELL.model_copy(update={"sim": CELL.sim.model_copy(update={"seed": 8})}))
    assert not truth.T_world_base.isclose(other.T_world_base, 1e-6, 1e-6)


def test_a_true_relation_given_in_the_description_replaces_the_draw() -> None:
    exact = PoseModel(position_m=(5.0, 0.1, -1.2), quat_wxyz=(0.0, 0.0, 0.0, 1.0))
    truth_section = CELL.sim.truth.model_copy(update={"base": exact})
    cell = CELL.model_copy(update={"sim": CELL.sim.model_copy(update={"truth": truth_section})})
    assert resolve_truth(cell).T_world_base.isclose(exact.to_pose())


def test_missing_nominal_geometry_is_named() -> None:
    robot = CELL.robot.model_copy(update={"mounts": {}})
    with pytest.raises(SimWorldError, match=r"robot\.mounts\.c1 \(T_flange_c1\)"):
        resolve_truth(CELL.model_copy(update={"robot": robot}))


def test_the_tracker_measures_the_reflector_on_c2_from_the_start() -> None:
    world = make_world()
    world.step(0.1)
    reading = world.latest_reading
    assert reading is not None
    assert reading.status is TrackerStatus.OK, reading.reason
    assert reading.target == "c2"
    truth = world.body_poses()["reflector"]
    error = pose_error(truth, reading.pose)
    assert error.position_m < 150e-6
    assert error.rotation_rad < math.radians(0.06)
    readings = world.take_readings()
    assert len(readings) == 11  # 100 Hz over 0.1 s, both ends
    assert world.take_readings() == []
    inputs = world.plc.process_image().inputs
    assert inputs["tracker.status"] == 0
    assert inputs["tracker.x_m"] == pytest.approx(readings[-1].position_m[0], abs=1e-12)


def test_an_occluder_on_the_beam_breaks_it_and_the_tracker_reacquires() -> None:
    world = make_world()
    world.step(0.05)
    p = world.body_poses()["reflector"].position
    world.add_occluder(OccluderSpec(id="person", center_m=tuple(p * 0.5), radius_m=0.3))
    world.step(0.05)
    assert world.latest_reading.status is TrackerStatus.BEAM_BROKEN
    world.remove_occluder("person")
    world.step(1.0)
    assert world.latest_reading.status is TrackerStatus.ACQUIRING
    world.step(2.0)
    assert world.latest_reading.ok
    box = OccluderSpec(id="cart", center_m=tuple(p * 0.7), half_extents_m=(0.2, 0.2, 0.2))
    world.add_occluder(box)
    world.step(0.05)
    assert "blocked" in world.latest_reading.reason
    with pytest.raises(SimWorldError, match="no occluder 'ghost'"):
        world.remove_occluder("ghost")


def test_the_reflector_moves_between_bodies_with_a_beam_break() -> None:
    world = make_world()
    world.mount_reflector("hexapod-1")
    world.step(0.05)
    assert world.latest_reading.status is not TrackerStatus.OK
    world.step(3.0)
    reading = world.latest_reading
    assert reading.ok
    assert reading.target == "hexapod-1"
    expected = world.truth.T_world_module_capto["hexapod-1"] @ world.truth.T_capto_reflector
    assert pose_error(expected, reading.pose).position_m < 150e-6
    with pytest.raises(SimWorldError, match="places: c1, c2, chuck, hexapod-1"):
        world.mount_reflector("tripod-9")
    world.mount_reflector(None)
    world.step(0.05)
    assert world.latest_reading.status is TrackerStatus.NO_TARGET


def dock(world: SimWorld, module: str) -> None:
    set_outputs(world, {"chuck_release": True}, settle_s=CHUCK_ACTUATION_S + 0.05)
    move(world, flange_at(world, world.truth.T_world_module_capto[module]))
    set_outputs(world, {"chuck_release": False}, settle_s=CHUCK_ACTUATION_S + 0.05)


def test_docking_unlocking_dragging_locking_and_releasing_a_hexapod() -> None:
    world = make_world()
    dock(world, "hexapod-1")
    image = world.plc.process_image()
    assert image.inputs["chuck_clamped"] is True
    assert image.inputs["docked.hexapod-1"] is True
    assert world.chuck_holds == "hexapod-1"
    set_outputs(world, {"unlock.hexapod-1": True}, settle_s=0.3)
    assert world.plc.process_image().inputs["locked.hexapod-1"] is False
    with pytest.raises(InterlockError, match="hexapod-1 is docked and unlocked"):
        world.plc.request_outputs({"chuck_release": True})
    start = world.modules["hexapod-1"].T_world_capto
    target_world = Pose.from_translation([0.0, 0.004, 0.0]) @ start
    move(world, flange_at(world, target_world), speed_mps=0.002)
    world.step(0.1)
    # The module came along with the chuck; its friction loads the robot, which gives a
    # little (the double's compliance is 1 µm/N), so the capto misses the target a bit.
    moved = world.modules["hexapod-1"].T_world_capto
    seat = world.body_poses()["robot/chuck"] @ world.truth.T_chuck_capto
    assert pose_error(moved, seat).position_m < 10e-6  # clamp repeatability only
    assert 10e-6 < pose_error(moved, target_world).position_m < 200e-6
    force = np.linalg.norm(world.robot.external_force_N)
    assert 40.0 * 0.9 < force < 75.0
    set_outputs(world, {"unlock.hexapod-1": False}, settle_s=0.3)
    assert world.plc.process_image().inputs["locked.hexapod-1"] is True
    before = world.modules["hexapod-1"].T_world_capto
    set_outputs(world, {"chuck_release": True}, settle_s=CHUCK_ACTUATION_S + 0.05)
    assert world.chuck_holds is None
    after = world.modules["hexapod-1"].T_world_capto
    spring_back = pose_error(before, after).position_m
    assert 5e-6 < spring_back < 60e-6  # tens of µm, opposite to the drag
    assert (after.position - before.position) @ [0.0, 1.0, 0.0] < 0.0
    world.step(0.3)
    assert np.linalg.norm(world.robot.external_force_N) == 0.0
    assert any("released hexapod-1" in e.message for e in world.events)


def test_a_misaligned_chuck_does_not_clamp() -> None:
    world = make_world()
    set_outputs(world, {"chuck_release": True}, settle_s=CHUCK_ACTUATION_S + 0.05)
    off = Pose.from_translation([0.003, 0.0, 0.0]) @ world.truth.T_world_module_capto["hexapod-1"]
    move(world, flange_at(world, off))
    set_outputs(world, {"chuck_release": False}, settle_s=CHUCK_ACTUATION_S + 0.05)
    assert world.plc.process_image().inputs["chuck_clamped"] is False
    assert world.chuck_holds is None
    assert any("not clamped" in e.message for e in world.events)
    with pytest.raises(InterlockError, match=r"not on hexapod-1|not clamped"):
        world.plc.request_outputs({"unlock.hexapod-1": True})


def test_dragging_a_locked_module_is_a_collision_stop() -> None:
    world = make_world()
    dock(world, "hexapod-1")
    away = Pose.from_translation([0.0, 0.0, 0.01]) @ world.truth.T_world_module_capto["hexapod-1"]
    world.robot.move_l(flange_at(world, away), 0.01)
    world.step(0.5)
    assert world.robot.stops >= 1
    assert any("dragging locked module hexapod-1" in e.message for e in world.events)


def test_drilling_with_pre_pressure_through_the_plc_records_the_hole() -> None:
    world = make_world()
    world.mount_tool("drill")
    assert world.robot.payload[0] == pytest.approx(6.0)
    drill_over(world, "h2", press_m=0.5e-3)
    world.step(0.05)
    assert world.plc.process_image().inputs["pre_pressure"] is True
    # The foot (100 N/mm) and the double's compliance (1 µm/N) share the 0.5 mm press.
    force = np.linalg.norm(world.robot.external_force_N)
    assert force == pytest.approx(1e5 * 0.5e-3 / (1.0 + 1e5 * 1e-6), rel=0.02)
    set_outputs(world, {"spindle_on": True}, settle_s=1.1)
    set_outputs(world, {"drill_feed": True}, settle_s=0.0)
    feed_start = world.t_s
    assert world.run_until(lambda w: w.plc.process_image().inputs["depth_reached"], 6.0)
    assert world.t_s - feed_start == pytest.approx(5.0, abs=0.05)  # 3 mm at 0.6 mm/s
    set_outputs(world, {"drill_feed": False, "spindle_on": False}, settle_s=0.5)
    [hole] = world.drilled_holes
    assert hole.hole_id == "h2"
    assert hole.pre_pressure
    assert hole.position_error_m < 50e-6  # the tip holds on the plate
    assert any("drilled h2" in e.message for e in world.events)


def test_the_plc_refuses_to_feed_a_drill_that_is_not_pressed() -> None:
    world = make_world()
    world.mount_tool("drill")
    drill_over(world, "h1", press_m=-0.1e-3)
    set_outputs(world, {"spindle_on": True}, settle_s=1.1)
    with pytest.raises(InterlockError, match="no pre-pressure"):
        world.plc.request_outputs({"drill_feed": True})


def test_the_e_stop_stops_the_robot_through_the_bridge() -> None:
    world = make_world()
    world.plc.estop(True, "test")
    world.step(0.02)
    assert world.robot.stops == 1


def test_opening_the_chuck_with_the_drill_in_it_drops_the_drill() -> None:
    world = make_world()
    world.mount_tool("drill")
    set_outputs(world, {"chuck_release": True}, settle_s=0.05)
    assert world.chuck_holds is None
    assert any("drill fell out" in e.message for e in world.events)


def test_body_poses_name_every_body() -> None:
    world = make_world()
    world.mount_tool("drill")
    names = set(world.body_poses())
    assert {
        "robot/base",
        "robot/flange",
        "robot/c1",
        "robot/c2",
        "robot/chuck",
        "module/hexapod-1",
        "module/pogo-1",
        "frame/frame-1/capto",
        "frame/frame-1",
        "drill/bushing",
        "reflector",
    } <= names


def test_the_same_seed_gives_the_same_world() -> None:
    def run() -> list[np.ndarray]:
        world = make_world()
        world.step(0.5)
        return [r.pose.matrix for r in world.take_readings()]

    np.testing.assert_array_equal(run(), run())


def test_a_plc_cycle_that_does_not_divide_the_robot_tick_is_refused() -> None:
    cell = CELL.model_copy(update={"plc": CELL.plc.model_copy(update={"cycle_ms": 3.0})})
    with pytest.raises(SimWorldError, match="must divide"):
        make_world(cell)


@pytest.mark.parametrize("stiffness_times_compliance", [0.1, 2.0, 20.0, 200.0])
def test_the_wrench_coupling_settles_two_springs_in_series(stiffness_times_compliance) -> None:
    """A contact spring k on a robot of compliance C: F* = −k·z0 / (1 + k·C), any k·C."""
    k, z0 = 2e6, 20e-6
    compliance = stiffness_times_compliance / k
    coupling = WrenchCoupling()
    applied = np.zeros(6)
    for _ in range(2000):  # 8 s of ticks
        z = z0 + compliance * applied[0]  # the robot gives way under the applied force
        applied = coupling.update(np.array([-k * z, 0, 0, 0, 0, 0]))
    expected = -k * z0 / (1.0 + stiffness_times_compliance)
    assert applied[0] == pytest.approx(expected, rel=1e-3)


def test_a_soft_robot_drags_a_module_without_the_coupling_blowing_up() -> None:
    cell = CELL
    truth = resolve_truth(cell)
    start = flange_at_truth(truth, "hexapod-1", 0.1)
    world = SimWorld(cell, KinematicRobot(start, compliance_m_per_N=1e-4))  # soft servo
    dock(world, "hexapod-1")
    set_outputs(world, {"unlock.hexapod-1": True}, settle_s=0.3)
    target = Pose.from_translation([0.0, 0.004, 0.0]) @ world.modules["hexapod-1"].T_world_capto
    move(world, flange_at(world, target), speed_mps=0.002)
    world.step(1.0)
    force = np.linalg.norm(world.robot.external_force_N)
    assert force < 1.2 * np.linalg.norm([60.0, 60.0, 75.0])
    applied = []
    for _ in range(50):  # 0.2 s at rest: the contact is settled, not ringing
        world.step(0.004)
        applied.append(world.end_effector.contact.applied.copy())
    ripple = np.ptp(np.array(applied), axis=0)
    assert ripple[:3].max() < 0.01 * force


def test_the_cell_with_the_simulated_irb4400_starts_in_the_trackers_view() -> None:
    world = SimWorld.from_cell(CELL)
    world.step(0.1)
    assert world.latest_reading.ok, world.latest_reading.reason
    reported = world.robot.reported_flange_pose()
    assert pose_error(reported, READY_T_BASE_FLANGE).position_m < 1e-5
    true_flange = world.body_poses()["robot/flange"]
    nominal_flange = CELL.robot.base.to_pose() @ reported
    assert 0.5e-3 < pose_error(true_flange, nominal_flange).position_m < 30e-3  # uncalibrated


def test_robot_error_overrides_are_checked() -> None:
    def with_robot(values: dict) -> CellDescription:
        return CELL.model_copy(update={"sim": CELL.sim.model_copy(update={"robot": values})})

    stiff = SimWorld.from_cell(with_robot({"backlash_rad": [0, 0, 0, 0, 0, 0]}))
    assert stiff.robot.params.backlash_rad == (0, 0, 0, 0, 0, 0)
    with pytest.raises(SimWorldError, match=r"\[sim\.robot\].*known fields: length_sigma_m"):
        SimWorld.from_cell(with_robot({"backlash": 1.0}))
    with pytest.raises(SimWorldError, match=r"\[sim\.robot\]: RobotErrorParams\.length_sigma_m"):
        SimWorld.from_cell(with_robot({"length_sigma_m": -1.0}))
