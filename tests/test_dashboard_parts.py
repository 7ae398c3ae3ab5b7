"""The dashboard's pure parts: timeline, per-axis differences, scene geometry, layout, blueprint."""

from __future__ import annotations

import numpy as np
import pytest
import rerun.blueprint as rrb
from pytransform3d import rotations as pr
from pytransform3d import transformations as pt

from cell import protocol as p
from cell.celldesc import load_cell
from cell.dashboard import CellLayout, default_blueprint, scene, series
from cell.dashboard.blueprint import work_zone
from cell.dashboard.timeline import LogLine, RunTimeline
from cell.geometry import Pose, pose_error
from cell.kinematics import irb4400
from cell.pose_model import PoseModel

POSE = PoseModel(position_m=(1.0, 2.0, 3.0))


def _started(timeline: RunTimeline) -> None:
    timeline.on_event(
        p.RunStarted(
            t_s=0.0,
            run_id="r",
            task_file="tasks/hexapod.xml",
            tasks=(
                p.RunTask(id="probe", kind="probe", subject="hexapod-1"),
                p.RunTask(id="adjust", kind="adjust", subject="hexapod-1"),
                p.RunTask(id="lock", kind="lock", subject="hexapod-1"),
            ),
            T_world_base=POSE,
        )
    )


def test_a_resumed_run_shows_the_tasks_done_before_as_done() -> None:
    timeline = RunTimeline()
    tasks = tuple(p.RunTask(id=name, kind=name) for name in ("probe", "dock", "adjust"))
    lines = timeline.on_event(
        p.RunStarted(t_s=0.0, run_id="r", tasks=tasks, T_world_base=POSE, first_task=2)
    )
    assert "resumed at task 3" in lines[0].text
    assert [row.status for row in timeline.tasks.values()] == ["done", "done", "pending"]
    assert "| ✓ | probe | probe |  | done before the run was resumed |" in (
        timeline.status_markdown()
    )


def test_the_timeline_follows_tasks_and_highlights_the_current_one() -> None:
    timeline = RunTimeline()
    _started(timeline)
    lines = timeline.on_event(
        p.TaskStarted(t_s=1, run_id="r", task_id="adjust", task_kind="adjust")
    )
    assert lines == [LogLine("tasks", "INFO", "▶ adjust adjust (hexapod-1) started")]
    iteration = p.CompensationIteration(
        t_s=2,
        run_id="r",
        task_id="adjust",
        point="capto",
        iteration=1,
        B=POSE,
        L=POSE,
        R=POSE,
        S=POSE,
        V=POSE,
        eps_p_m=42e-6,
        eps_r_rad=3e-4,
        within_tolerance=True,
    )
    assert timeline.on_event(iteration) == []
    page = timeline.status_markdown()
    assert "| **▶** | **adjust** | **adjust** | **hexapod-1** | **iteration 2: ε_p 42.0 µm" in page
    assert "| · | lock | lock | hexapod-1 |  |" in page
    lines = timeline.on_event(p.TaskFinished(t_s=3, run_id="r", task_id="adjust", duration_s=2.5))
    assert lines[0].text == (
        "✓ adjust finished in 2.5 s after 2 iteration(s), ε_p 42.0 µm, ε_r 300 µrad"
    )
    assert timeline.current is None
    assert "**" not in timeline.status_markdown().split("\n", 1)[1]
    assert "| ✓ | adjust | adjust | hexapod-1 | 2.5 s, 2 it., ε_p 42.0 µm" in (
        timeline.status_markdown()
    )
    # with the controller's count of corrections, the page says what the report says
    timeline.on_event(
        p.TaskFinished(t_s=3, run_id="r", task_id="adjust", duration_s=2.5, iterations=1)
    )
    assert "| ✓ | adjust | adjust | hexapod-1 | 2.5 s, 1 correction, ε_p 42.0 µm" in (
        timeline.status_markdown()
    )


def test_the_timeline_reports_failures_faults_and_the_estop() -> None:
    timeline = RunTimeline()
    _started(timeline)
    timeline.on_event(p.TaskStarted(t_s=1, run_id="r", task_id="lock", task_kind="lock"))
    failed = timeline.on_event(
        p.TaskFailed(t_s=2, run_id="r", task_id="lock", code="interlock", reason="not docked")
    )
    assert failed == [LogLine("tasks", "ERROR", "✗ lock failed: interlock: not docked")]
    fault = timeline.on_event(
        p.DeviceFault(t_s=2, device="plc/p1", code="interlock", reason="unlock | refused")
    )
    assert fault[0].text == "plc/p1 refused (interlock): unlock | refused"
    assert (
        timeline.on_estop(p.EStop(active=True, source="plc/p1", reason="door"))[0].level == "ERROR"
    )
    page = timeline.status_markdown()
    assert "**E-STOP active: plc/p1: door**" in page
    assert "| ✗ | lock | lock | hexapod-1 | interlock: not docked |" in page
    assert timeline.on_estop(p.EStop(active=False, source="operator"))[0].text == (
        "e-stop cleared by operator"
    )
    assert timeline.on_estop(p.EStop(active=False, source="operator")) == []
    finished = timeline.on_event(p.RunFinished(t_s=3, run_id="r", status="failed", reason="x"))
    assert finished == [LogLine("tasks", "ERROR", "run r failed: x")]
    unknown = timeline.on_event(p.UnknownEvent(event="new", body='{"event": "new"}'))
    assert unknown == [LogLine("tasks", "DEBUG", 'unknown controller event: {"event": "new"}')]


def test_presence_and_beam_changes_are_logged_once() -> None:
    timeline = RunTimeline()
    robot = p.DeviceId("robot", "r1")
    assert timeline.on_presence(robot, True)[0].text == "robot/r1 is on the bus"
    assert timeline.on_presence(robot, False)[0].level == "WARN"
    assert timeline.on_beam("tracker/t1", "ok", "R1") == []
    assert timeline.on_beam("tracker/t1", "beam_broken", "R1")[0].text == (
        "tracker/t1: beam broken (R1)"
    )
    assert timeline.on_beam("tracker/t1", "beam_broken", "R1") == []
    assert timeline.on_beam("tracker/t1", "ok", "R1")[0].text == "tracker/t1 has R1 again"
    assert "Devices: robot/r1 lost" in timeline.status_markdown()


def test_the_difference_per_axis_has_the_norms_of_pose_error() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        B = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
        L = B @ Pose.from_rotvec(rng.normal(size=3) * 1e-4, rng.normal(size=3) * 1e-3)
        dp, dr = series.difference(B, L)
        error = pose_error(B, L)
        assert np.linalg.norm(dp) == pytest.approx(error.position_m, rel=1e-12)
        assert np.linalg.norm(dr) == pytest.approx(error.rotation_rad, rel=1e-9)
        # The rotation vector is that of L·B⁻¹ in world: pytransform3d as the oracle.
        T = pt.concat(pt.invert_transform(B.matrix), L.matrix)  # concat(A, B) is B·A
        np.testing.assert_allclose(dr, pr.compact_axis_angle_from_matrix(T[:3, :3]), atol=1e-12)


def test_transforms_reach_rerun_as_xyzw() -> None:
    pose = Pose.from_euler_zyx([0.1, 0.2, 0.3], 0.4, -0.2, 0.7)
    transform = scene.transform(pose)
    w, x, y, z = pose.quat
    np.testing.assert_allclose(transform.quaternion.as_arrow_array().to_pylist()[0], [x, y, z, w])
    np.testing.assert_allclose(transform.translation.as_arrow_array().to_pylist()[0], pose.position)


def test_the_arm_is_drawn_through_its_link_frames() -> None:
    arm = irb4400()
    q = [0.3, -0.2, 0.4, 1.0, 0.5, -0.7]
    points = scene.link_points(arm, q)
    assert points.shape == (7, 3)
    np.testing.assert_allclose(points[0], 0.0)
    np.testing.assert_allclose(points[-1], arm.forward(q).position, atol=1e-12)
    np.testing.assert_allclose(points[1], [0.2 * np.cos(0.3), 0.2 * np.sin(0.3), 0.68], atol=1e-12)


def test_a_broken_beam_is_short_dashes_towards_the_reflector() -> None:
    reflector = np.array([4.0, 0.3, -0.3])
    (whole,) = scene.beam_strips(reflector, ok=True)
    np.testing.assert_allclose(whole, [np.zeros(3), reflector])
    dashes = scene.beam_strips(reflector, ok=False)
    assert len(dashes) == 6
    ends = np.concatenate(dashes)
    assert np.linalg.norm(ends, axis=1).max() == pytest.approx(
        scene.BROKEN_BEAM_FRACTION * np.linalg.norm(reflector)
    )
    directions = ends[1:] / np.linalg.norm(ends[1:], axis=1)[:, None]
    np.testing.assert_allclose(directions, np.tile(reflector / np.linalg.norm(reflector), (11, 1)))
    assert scene.beam_strips(None, ok=False) == []


def test_errors_are_coloured_against_the_tolerance() -> None:
    assert scene.error_colour(50e-6, 50e-6) == scene.GREEN
    assert scene.error_colour(99e-6, 50e-6) == scene.AMBER
    assert scene.error_colour(101e-6, 50e-6) == scene.RED


def test_the_layout_is_the_descriptions_nominal_cell() -> None:
    cell = load_cell()
    layout = CellLayout.from_description(cell)
    assert layout.T_world_base is not None
    np.testing.assert_allclose(layout.T_world_base.position, cell.robot.base.position_m)
    assert [m.id for m in layout.modules] == ["hexapod-1", "pogo-1"]
    assert [h.id for h in layout.holes] == ["h1", "h2", "h3", "h4"]
    frame = cell.drill_frame
    expected = frame.capto.to_pose() @ frame.frame.to_pose()
    assert layout.frame_from_capto(layout.T_world_frame_capto).isclose(expected)
    assert layout.module("nope") is None
    bare = CellLayout.from_description(cell.model_copy(update={"modules": [], "drill_frame": None}))
    assert bare.modules == ()
    assert bare.frame_from_capto(Pose.identity()) is None


def test_the_default_blueprint_looks_at_the_work_zone() -> None:
    layout = CellLayout.from_description(load_cell())
    blueprint = default_blueprint(layout)
    assert isinstance(blueprint, rrb.Blueprint)
    places = [m.T_world_capto.position for m in layout.modules]
    places.append(layout.T_world_frame_capto.position)
    np.testing.assert_allclose(work_zone(layout), np.mean(places, axis=0))


def _path_event(correction_pass: int, error_mm: float) -> p.PathDeviation:
    arc = [0.001 * k for k in range(5)]
    return p.PathDeviation(
        t_s=1.0,
        run_id="r",
        task_id="contour",
        point="tcp",
        correction_pass=correction_pass,
        arc_m=arc,
        error_m=[(0.0, error_mm * 1e-3, 0.0)] * len(arc),
    )


def test_the_path_error_before_and_after_is_plotted_along_the_path(tmp_path) -> None:
    """Seed 002: the error along the path, raw (pass 0) and corrected (pass 1), overlaid on
    the arc-length timeline."""
    from dashboard_rrd import read_rrd

    from cell.dashboard import Dashboard, Sinks, close_recording, open_recording
    from cell.dashboard.ingest import Arrival

    layout = CellLayout.from_description(load_cell())
    path = tmp_path / "path.rrd"
    rec, _ = open_recording(Sinks(save=path), default_blueprint(layout), recording_id="t")
    dashboard = Dashboard(rec, layout)
    key = "cell/lab/controller/event"
    for event in (_path_event(0, 2.5), _path_event(1, 0.1)):
        dashboard.handle(Arrival("controller", key, p.encode(event), 1.0))
    close_recording(rec)
    rrd = read_rrd(path)
    before = rrd.series(f"{series.PATH}/contour/pass_0")
    after = rrd.series(f"{series.PATH}/contour/pass_1")
    assert len(before) == len(after) == 5
    assert before[0] == pytest.approx([0.0, 2.5, 0.0, 2.5])
    assert after[0] == pytest.approx([0.0, 0.1, 0.0, 0.1])
    lines = rrd.texts("/log/tasks")
    assert any(
        "contour: path error 2.500 mm (mean vector) over 4 mm, correction 0" in t for t in lines
    )
