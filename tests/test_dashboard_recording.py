"""The dashboard on a loopback bus, fed by a scripted cell: what the recorded .rrd shows.

One recording per module: the hexapod run of thesis fig. 8.6 with a beam break,
then a drilling run that fails on a PLC interlock, an event type this build
does not know and a payload that is not a message at all.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from dashboard_rrd import Recording, read_rrd
from dashboard_sequence import CellScript, drill_run, hexapod_run, publish

from cell import protocol as p
from cell.bus import EVENT, free_endpoint, open_session
from cell.celldesc import load_cell
from cell.dashboard import (
    CellLayout,
    Dashboard,
    Sinks,
    close_recording,
    default_blueprint,
    open_recording,
    run_dashboard,
    scene,
    series,
)
from cell.geometry import Pose
from cell.kinematics import irb4400

PLAIN = {"multicast_scouting": False}
SPEED = 3.0  # the script's 14 s in under 5 s; the 0.6 s beam break still spans frames


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("dashboard") / "recording.rrd"
    endpoint = free_endpoint()
    layout = CellLayout.from_description(load_cell())
    script = CellScript(seed=3)
    hexapod = hexapod_run(script)
    drill = drill_run(script)
    with (
        open_session(listen=[endpoint], name="controller", **PLAIN) as publisher,
        open_session(connect=[endpoint], name="dashboard", **PLAIN) as bus,
    ):
        rec, _ = open_recording(Sinks(save=path), default_blueprint(layout), recording_id="t")
        dashboard = Dashboard(rec, layout)
        stop, ready = threading.Event(), threading.Event()
        worker = threading.Thread(
            target=run_dashboard,
            args=(bus, dashboard, stop),
            kwargs={"rate_hz": 25.0, "on_ready": lambda _key: ready.set()},
        )
        worker.start()
        assert ready.wait(10.0)
        bus.wait_for(p.DeviceId("dashboard", "dashboard"), 5.0)
        publisher.wait_for(p.DeviceId("dashboard", "dashboard"), 5.0)
        publish(publisher, script.steps, speed=SPEED)
        keys = publisher.keys
        header = p.encode(p.Ack())[:4]
        publisher.session.put(
            keys.controller_event(), header + b'{"event": "spindle_torque", "t_s": 1.0}'
        )
        publisher.session.put(keys.controller_event(), b"not a cell message")
        publisher.put(
            keys.event(p.DeviceId("plc", "p1")),
            p.DeviceEvent(t_s=1.0, level="warning", code="interlock", text="unlock refused"),
            EVENT,
        )
        time.sleep(0.3)
        stop.set()
        worker.join(10.0)
        close_recording(rec)
    return {"rrd": read_rrd(path), "hexapod": hexapod, "drill": drill, "stats": dashboard.stats}


@pytest.fixture(scope="module")
def rrd(recorded: dict) -> Recording:
    return recorded["rrd"]


def test_the_scene_has_every_part_of_the_cell(rrd: Recording) -> None:
    expected = {
        scene.WORLD,
        scene.TRACKER,
        scene.BEAM,
        scene.TARGET,
        scene.ROBOT,
        scene.LINKS,
        scene.FLANGE,
        scene.REFLECTOR,
        scene.TOOL,
        f"{scene.FLANGE}/chuck",
        f"{scene.FLANGE}/c2",
        "/world/modules/hexapod-1/body",
        "/world/modules/hexapod-1/reference",
        "/world/modules/hexapod-1/probed",
        "/world/modules/pogo-1/body",
        scene.DRILL_FRAME,
        scene.PLATE,
        scene.HOLES_PLANNED,
        scene.HOLES_DRILLED,
        *(f"{scene.COMPENSATION}/{name}" for name in ("B", "L", "R", "S", "error")),
        "/world/sim_truth/flange",
        "/world/sim_truth/hexapod-1/capto",
        "/status",
        "/log/tasks",
        "/log/devices",
    }
    assert expected <= rrd.paths, sorted(expected - rrd.paths)
    assert rrd.static[scene.WORLD]["ViewCoordinates:xyz"] == [[3, 5, 1]]  # RIGHT_HAND_Z_UP
    assert rrd.blueprints == 1


def test_eps_p_and_eps_r_are_the_events_values_in_um_and_urad(recorded: dict) -> None:
    rrd = recorded["rrd"]
    iterations = recorded["hexapod"]["docking"] + recorded["hexapod"]["adjust"]
    events = iterations + recorded["drill"]["iterations"]
    assert rrd.series(series.EPS_P) == [[e.eps_p_m * 1e6, 50.0] for e in events]
    assert rrd.series(series.EPS_R) == [[e.eps_r_rad * 1e6, 500.0] for e in events]
    assert rrd.static[series.EPS_P]["SeriesLines:names"] == ["ε_p", "a_p"]
    adjust = recorded["hexapod"]["adjust"]
    assert [e.iteration for e in adjust] == [0, 1, 2]
    assert [e.within_tolerance for e in adjust] == [False, False, True]


def test_convergence_is_charted_per_iteration_in_decades_of_the_tolerance(recorded: dict) -> None:
    rrd = recorded["rrd"]
    charts = [
        (row["BarChart:abscissa"][0]["buffer"], row["BarChart:values"][0]["buffer"])
        for row in rrd.rows[series.CONVERGENCE_P]
    ]
    events = recorded["hexapod"]["docking"] + recorded["hexapod"]["adjust"]
    events += recorded["drill"]["iterations"]
    assert len(charts) == len(events)  # one chart per iteration
    tasks: dict[str, list] = {}
    for event in events:
        tasks.setdefault(event.task_id, []).append(event)
    assert len(tasks) > 2
    for task in tasks.values():
        x, bars = charts[len(task) - 1]  # the chart after the task's last iteration
        charts = charts[len(task) :]
        assert x == [float(e.iteration) for e in task]  # this task's iterations only
        expected = [math.log10(e.eps_p_m / 50e-6) for e in task]
        assert bars == pytest.approx(expected, rel=1e-12)
    first = math.log10(events[0].eps_p_m / 50e-6)
    assert first > 1.0  # millimetres from the target: more than ten times a_p


def test_per_axis_deviation_and_correction_follow_the_iterations(recorded: dict) -> None:
    rrd = recorded["rrd"]
    last = recorded["hexapod"]["adjust"][-1]
    B, L, R, S = (m.to_pose() for m in (last.B, last.L, last.R, last.S))
    index = len(recorded["hexapod"]["docking"]) + len(recorded["hexapod"]["adjust"]) - 1
    deviation = rrd.series(series.DEVIATION)[index]
    np.testing.assert_allclose(deviation, (L.position - B.position) * 1e6, rtol=1e-12)
    correction = rrd.series(series.CORRECTION)[index]
    np.testing.assert_allclose(correction, (S.position - R.position) * 1e6, rtol=1e-12)
    assert np.linalg.norm(deviation) == pytest.approx(last.eps_p_m * 1e6, rel=1e-9)
    rotation = rrd.series(series.DEVIATION_ROTATION)[index]
    assert np.linalg.norm(rotation) == pytest.approx(last.eps_r_rad * 1e6, rel=1e-6)


def _lines(rrd: Recording, path: str) -> list[tuple[str, str]]:
    return list(zip(rrd.column(path, "TextLog:level"), rrd.texts(path), strict=True))


def test_the_task_log_holds_every_task_in_order_with_the_failure(recorded: dict) -> None:
    lines = _lines(recorded["rrd"], "/log/tasks")
    texts = [text for level, text in lines if level != "DEBUG"]
    order = [*recorded["hexapod"]["tasks"], *recorded["drill"]["tasks"]]
    started = [t.split()[1] for t in texts if t.startswith("▶")]
    assert started == order
    finished = [t.split()[1] for t in texts if t.startswith("✓")]
    assert finished == order[:-1]
    assert texts[-2].startswith("✗ drill-h3 failed: interlock: plc/p1 refused drill_feed")
    assert texts[-1].startswith("run 20261213-121000-drill-0002 failed")
    assert ("ERROR", texts[-2]) in lines


def test_device_faults_interlocks_and_unknown_events_are_logged_not_fatal(recorded: dict) -> None:
    rrd = recorded["rrd"]
    devices = rrd.texts("/log/devices")
    assert "tracker/t1: beam broken (R1)" in devices
    assert "tracker/t1 has R1 again" in devices
    assert any(t.startswith("plc/p1 refused (interlock): drill_feed refused") for t in devices)
    assert "plc/p1 (interlock): unlock refused" in devices
    assert any("cannot read cell/lab/controller/event" in t for t in devices)
    debug = [text for level, text in _lines(rrd, "/log/tasks") if level == "DEBUG"]
    assert debug == ['unknown controller event: {"event": "spindle_torque", "t_s": 1.0}']
    assert recorded["stats"].decode_errors == 1


def test_the_beam_is_drawn_broken_while_the_tracker_has_no_target(rrd: Recording) -> None:
    colours = rrd.column(scene.BEAM, "LineStrips3D:colors")
    strips = [row["LineStrips3D:strips"] for row in rrd.rows[scene.BEAM]]
    broken = [i for i, c in enumerate(colours) if c == _rgba(scene.RED)]
    assert broken, "no frame showed the broken beam"
    assert all(len(strips[i]) == 6 for i in broken)  # dashes
    assert colours[-1] == _rgba(scene.GREEN)
    assert all(len(strips[i]) == 1 for i in range(len(strips)) if i not in broken)
    whole = np.asarray(strips[broken[0] - 1][0])
    dashes = np.asarray(strips[broken[0]]).reshape(-1, 3)
    assert np.linalg.norm(dashes, axis=1).max() < 0.5 * np.linalg.norm(whole[1])


def _rgba(rgb: tuple[int, int, int]) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def test_the_robot_is_drawn_from_its_joints_at_the_controllers_base(rrd: Recording) -> None:
    cell = load_cell()
    T_world_base = cell.robot.base.to_pose()
    base = rrd.rows[scene.ROBOT][-1]
    np.testing.assert_allclose(base["Transform3D:translation"][0], T_world_base.position)
    x, y, z, w = base["Transform3D:quaternion"][0]
    np.testing.assert_allclose(
        Pose.from_quat([0, 0, 0], [w, x, y, z]).rotation_matrix,
        T_world_base.rotation_matrix,
        atol=1e-6,
    )
    links = rrd.rows[scene.LINKS][-1]["LineStrips3D:strips"][0]
    flange = rrd.rows[scene.FLANGE][-1]["Transform3D:translation"][0]
    assert len(links) == 7
    np.testing.assert_allclose(links[-1], flange, atol=1e-5)  # the strip ends at the flange
    np.testing.assert_allclose(links[0], [0.0, 0.0, 0.0])
    assert irb4400().frames([0.0] * 6).shape == (7, 4, 4)


def test_the_hexapod_is_drawn_where_the_adjustment_left_it(recorded: dict) -> None:
    rrd = recorded["rrd"]
    last = recorded["hexapod"]["adjust"][-1]
    body = [r for r in rrd.rows["/world/modules/hexapod-1/body"] if "Transform3D:translation" in r]
    label = body[-1]["Boxes3D:labels"][0]
    assert label == "hexapod-1 (hexapod, locked)"
    L = last.L.to_pose()
    adjusted = [
        r for r in body if np.allclose(r["Transform3D:translation"][0], L.position, atol=1e-6)
    ]
    assert adjusted, "the body never stood at the last measured capto"
    reference = rrd.rows["/world/modules/hexapod-1/reference"][-1]
    np.testing.assert_allclose(reference["Transform3D:translation"][0], last.B.position_m)


def test_drilled_holes_are_coloured_by_their_error(recorded: dict) -> None:
    rrd = recorded["rrd"]
    drilled = rrd.rows[scene.HOLES_DRILLED][-1]
    assert drilled["Points3D:labels"] == ["h1 22 µm", "h2 70 µm"]
    assert drilled["Points3D:colors"] == [_rgba(scene.GREEN), _rgba(scene.AMBER)]
    holes = recorded["drill"]["holes"]
    np.testing.assert_allclose(
        [pt[:2] for pt in drilled["Points3D:positions"]],
        [holes[h].measured_m[:2] for h in ("h1", "h2")],
        atol=1e-7,
    )


def test_the_live_deviation_while_drilling_is_l_minus_b(recorded: dict) -> None:
    rrd = recorded["rrd"]
    samples = recorded["drill"]["deviation"]
    shown = np.array(rrd.series(series.DRILLING))
    expected = [(s.L.to_pose().position - s.B.to_pose().position) * 1e6 for s in samples]
    np.testing.assert_allclose(shown, expected, rtol=1e-12, atol=1e-12)
    assert np.abs(shown).max() > 30.0  # the feed's push of about 40 µm is visible


def test_the_status_page_highlights_the_running_task(rrd: Recording) -> None:
    pages = rrd.column("/status", "TextDocument:text")
    running = [page for page in pages if "**▶**" in page]
    assert any("**adjust-hexapod**" in page for page in running)
    assert all(page.count("**▶**") == 1 for page in running)
    final = pages[-1]
    assert "20261213-121000-drill-0002`: failed" in final
    assert "| ✗ | drill-h3 | drill | h3 | interlock: plc/p1 refused drill_feed" in final
