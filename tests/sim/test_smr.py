"""The ball prism (SMR) in the simulated cell: sites on the true surfaces, 3DOF readings,
target selection, and the reflector adapter's Capto indexes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_world import drill_over, make_world, set_outputs

from cell.geometry import Pose
from devices.sim.reflector import CAPTO_INDEXES, index_turn
from devices.sim.smr import GEOMETRY, SMR_RADIUS_M, SmrSite, ball_centre
from devices.sim.tracker import LTD800, SimTracker, TrackerStatus
from devices.sim.world import SMR, SimWorld, SimWorldError

R = SMR_RADIUS_M


def place(world: SimWorld, site: SmrSite) -> np.ndarray:
    """Put the ball on ``site``; its true centre in world."""
    world.place_smr(site)
    return world.body_poses()["smr"].position


def local(T_world: Pose, p_world: np.ndarray) -> np.ndarray:
    return T_world.inv().apply(p_world)


def test_plate_sites_lie_one_ball_radius_off_the_true_faces() -> None:
    world = make_world()
    frame = world.frame
    assert frame is not None
    T = frame.T_world_frame
    top = local(T, place(world, SmrSite("frame-1", "top", 0.07, 0.05)))
    front = local(T, place(world, SmrSite("frame-1", "front", 0.04, 0.0015)))
    upper = local(T, place(world, SmrSite("frame-1", "upper", 0.12, 0.001)))
    np.testing.assert_allclose(top, [0.07, 0.05, -R], atol=1e-12)  # eq. 6.15
    np.testing.assert_allclose(front, [-R, 0.04, 0.0015], atol=1e-12)  # eq. 6.16
    np.testing.assert_allclose(upper, [0.12, -R, 0.001], atol=1e-12)  # eq. 6.17
    # The true frame is not the nominal one: the sites follow the truth.
    nominal = world.cell.drill_frame.capto.to_pose() @ world.cell.drill_frame.frame.to_pose()
    assert np.linalg.norm(local(nominal, T.apply([0.07, 0.05, -R])) - top) > 1e-4


def test_capto_sites_lie_one_ball_radius_off_its_face_and_flats() -> None:
    world = make_world()
    world.mount_reflector("c2")
    C = world.modules["hexapod-1"].T_world_capto
    face = local(C, place(world, SmrSite("hexapod-1", "face", 0.02, -0.01)))
    assert face[2] == pytest.approx(R, abs=1e-12)
    for j in range(3):
        p = local(C, place(world, SmrSite("hexapod-1", f"flat{j}", 0.01, 0.012)))
        normal, along = GEOMETRY.flat_axes(j)
        # the flat is the plane n·x = w: the centre is r outside it
        assert normal @ p - GEOMETRY.capto.flat_distance_m == pytest.approx(R, abs=1e-12)
        assert along @ p == pytest.approx(0.01, abs=1e-12)
        assert p[2] == pytest.approx(0.012, abs=1e-12)
    normals = [GEOMETRY.flat_axes(j)[0] for j in range(3)]
    assert normals[0] @ [0.0, 1.0, 0.0] == pytest.approx(1.0)
    assert normals[1] @ normals[2] == pytest.approx(-0.5)  # 120° apart


def test_bushing_sites_touch_the_true_chamfer_face_and_sleeve_and_follow_the_robot() -> None:
    world = make_world()
    world.mount_tool("drill")
    B = Pose.from_matrix(world.end_effector.bodies()["bushing"])
    tip = local(B, place(world, SmrSite("bushing", "tip")))
    edge = GEOMETRY.bushing_hole_radius_m + GEOMETRY.bushing_chamfer_m
    # the ball rests on the chamfer's edge circle: every point of it lies r from the centre
    for angle in np.linspace(0.0, 2 * math.pi, 7):
        point = np.array([edge * math.cos(angle), edge * math.sin(angle), 0.0])
        assert np.linalg.norm(tip - point) == pytest.approx(R, abs=1e-12)
    assert tip[:2] == pytest.approx([0.0, 0.0])
    assert R - tip[2] == pytest.approx(GEOMETRY.bushing_sink_m)
    assert 0.1e-3 < GEOMETRY.bushing_sink_m < 0.5e-3  # "some tenths of a millimetre" (6.2.1)
    face = local(B, place(world, SmrSite("bushing", "front", 0.006, 0.004)))
    assert face[2] == pytest.approx(R, abs=1e-12)
    sleeve = local(B, place(world, SmrSite("bushing", "sleeve", 2.0, -0.03)))
    assert math.hypot(*sleeve[:2]) == pytest.approx(GEOMETRY.bushing_sleeve_radius_m + R)
    assert sleeve[2] == pytest.approx(-0.03)
    # The ball on the bushing moves with the robot.
    before = world.body_poses()["smr"].position
    shifted = world.robot.reported_flange_pose() @ Pose.from_translation([0, 0.02, 0])
    world.robot.move_l(shifted, 0.05)
    assert world.run_until(lambda w: not w.robot.moving, 10.0)
    moved = np.linalg.norm(world.body_poses()["smr"].position - before)
    assert moved == pytest.approx(0.02, abs=1e-4)


def test_a_ball_on_a_drilled_holes_edge_sits_on_its_axis_above_the_plate() -> None:
    world = make_world()
    world.mount_tool("drill")
    drill_over(world, "h2", press_m=0.5e-3)
    world.step(0.05)
    set_outputs(world, {"spindle_on": True}, settle_s=1.1)
    set_outputs(world, {"drill_feed": True}, settle_s=0.0)
    assert world.run_until(lambda w: w.plc.process_image().inputs["depth_reached"], 6.0)
    set_outputs(world, {"drill_feed": False, "spindle_on": False}, settle_s=0.5)
    [hole] = world.drilled_holes
    frame = world.frame
    assert frame is not None
    p = local(frame.T_world_frame, place(world, SmrSite("frame-1", "hole", hole="h2")))
    rho = 3e-3  # the 6 mm hole
    np.testing.assert_allclose(p[:2], hole.entry_xy_m, atol=1e-12)
    assert p[2] == pytest.approx(-math.sqrt(R**2 - rho**2))
    edge = np.array([hole.entry_xy_m[0] + rho, hole.entry_xy_m[1], 0.0])
    assert np.linalg.norm(p - edge) == pytest.approx(R)  # it touches the edge


def test_the_operator_cannot_put_the_ball_where_it_cannot_go() -> None:
    world = make_world()
    world.mount_reflector("hexapod-1")
    with pytest.raises(SimWorldError, match="adapter sits on the Capto of hexapod-1"):
        world.place_smr(SmrSite("hexapod-1", "face", 0.0, 0.01))
    with pytest.raises(SimWorldError, match="has not been drilled"):
        world.place_smr(SmrSite("frame-1", "hole", hole="h1"))
    with pytest.raises(SimWorldError, match="off the plate"):
        world.place_smr(SmrSite("frame-1", "top", 0.3, 0.05))
    with pytest.raises(SimWorldError, match="drill is not in the chuck"):
        world.place_smr(SmrSite("bushing", "tip"))
    with pytest.raises(SimWorldError, match="no feature 'top'"):
        world.place_smr(SmrSite("hexapod-1", "top", 0.0, 0.0))


def test_the_tracker_measures_the_ball_in_3dof_and_reacquires_when_turned_to_it() -> None:
    world = make_world()
    world.mount_reflector("c2")
    world.step(3.0)
    assert world.latest_reading is not None
    assert world.latest_reading.ok
    centre = place(world, SmrSite("frame-1", "top", 0.05, 0.04))
    world.step(0.1)
    assert world.latest_reading.pose is not None  # still on the reflector
    world.select_target(SMR)
    world.step(0.1)
    assert world.latest_reading.status in (TrackerStatus.BEAM_BROKEN, TrackerStatus.ACQUIRING)
    world.step(LTD800.reacquire_s + 0.1)
    reading = world.latest_reading
    assert reading.ok, reading.reason
    assert reading.target == SMR
    assert reading.pose is None
    assert reading.position_m is not None
    # LTD800 at 4 m: σ ≈ 19 µm per coordinate
    assert np.linalg.norm(reading.position_m - centre) < 150e-6
    # Moving the ball keeps the lock: the next reading is ok and on the new site.
    other = place(world, SmrSite("frame-1", "top", 0.15, 0.08))
    world.step(0.02)
    assert world.latest_reading.ok
    assert np.linalg.norm(world.latest_reading.position_m - other) < 150e-6


def test_the_ball_has_the_reflectors_position_errors() -> None:
    pose = Pose.from_euler_zyx([4.0, 0.3, -0.2], math.pi, math.pi / 2, 0.0)
    reflector, ball = SimTracker(LTD800, seed=3), SimTracker(LTD800, seed=3)
    for k in range(50):
        a = reflector.sample(k / 100.0, pose, np.zeros(3))
        b = ball.sample(k / 100.0, Pose.from_translation(pose.position), np.zeros(3), smr=True)
        assert a.ok
        assert b.ok
        assert b.pose is None
        np.testing.assert_allclose(a.position_m, b.position_m, atol=1e-15)


def test_the_adapter_turns_by_the_capto_index_and_faces_away_from_the_tracker() -> None:
    world = make_world()
    A = world.truth.T_capto_reflector.matrix
    C = world.modules["hexapod-1"].matrix
    for index in range(CAPTO_INDEXES):
        world.mount_reflector("hexapod-1", index=index)
        T = world.body_poses()["reflector"].matrix
        repeatability = np.linalg.inv(C @ index_turn(index) @ A) @ T
        assert np.linalg.norm(repeatability[:3, 3]) < 20e-6  # the clamping's few µm only
        world.step(LTD800.reacquire_s + 0.5)
        reading = world.latest_reading
        expected = TrackerStatus.OK if index == 0 else TrackerStatus.OUT_OF_ANGLE
        assert reading.status is expected, reading.reason
    turn = index_turn(1)[:3, :3]
    assert math.degrees(math.acos((np.trace(turn) - 1) / 2)) == pytest.approx(120.0)
    with pytest.raises(SimWorldError, match="clamps in 3 orientations"):
        world.mount_reflector("hexapod-1", index=3)


def test_ball_centre_is_the_body_pose_applied_to_the_local_point() -> None:
    rng = np.random.default_rng(0)
    T = Pose.from_rotvec(rng.normal(0, 1, 3), rng.normal(0, 0.5, 3))
    site = SmrSite("frame-1", "top", 0.02, 0.03)
    np.testing.assert_allclose(ball_centre(site, T.matrix), T.apply([0.02, 0.03, -R]))
