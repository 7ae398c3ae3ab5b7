"""Whole runs through the executor and the core handlers, on the in-process simulated cell."""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.clients import DeviceRefused
from cell.compensation import LoopStatus
from cell.controller.executor import RunResult, SetupError
from cell.geometry import Pose, pose_error
from cell.pose_model import PoseModel
from cell.protocol import (
    CompensationIteration,
    ControllerEvent,
    ControllerNote,
    DeviationSample,
    DeviceFault,
    HoleDrilled,
    Message,
    PoseSaved,
    RunFinished,
    RunStarted,
    TaskFailed,
    TaskFinished,
    TaskStarted,
    decode,
    encode,
)
from cell.report import read_report
from cell.tasks import TaskRegistry, TaskType, UnlockTask
from cell.tasks.sequence import TaskSequence
from devices.inproc import SimTruth
from tests.controller.harness import TASKS, Cell, calibrated_copy, without_verify

HEXAPOD = TASKS / "hexapod.xml"
A_P, A_R = 5e-5, 5e-4


def hexapod_core(tmp_path: Path) -> Path:
    """tasks/hexapod.xml up to the undock, without its verification."""
    path = tmp_path / "hexapod-core.xml"
    path.write_text(without_verify(HEXAPOD), encoding="utf-8")
    return path


STAGES = ("adjust-hexapod", "lock-hexapod", "undock-hexapod")
TRUE_CAPTO: dict[tuple[str, str], Pose] = {}
"""Simulation: hexapod-1's true capto at the end of each of `STAGES`, per run id."""


def _record_true_capto(cell: Cell) -> None:
    truth = SimTruth(cell.clients.world)

    def seen(event: Message) -> None:
        if isinstance(event, TaskFinished) and event.task_id in STAGES:
            TRUE_CAPTO[event.run_id, event.task_id] = truth.pose("hexapod-1.capto")

    cell.recorder.hooks.append(seen)


@pytest.fixture(scope="module")
def hexapod(
    tmp_path_factory: pytest.TempPathFactory, calibrated_store: Path
) -> Iterator[tuple[Cell, RunResult]]:
    cell = Cell(calibrated_copy(calibrated_store, tmp_path_factory.mktemp("hexapod") / "runs"))
    _record_true_capto(cell)
    result = cell.run(cell.load(HEXAPOD), allow_nominal=False)
    yield cell, result
    cell.close()


def test_the_hexapod_sequence_runs_to_its_verification_which_decides(
    hexapod: tuple[Cell, RunResult],
) -> None:
    """Every task up to the verification completes; the run's end is the verification's
    decision on what it measured (this cell's released module is truly about 70 µm off,
    the chain's calibration error, and the verification measures it out of tolerance)."""
    _, result = hexapod
    report = result.report
    assert [t.type for t in report.tasks] == [
        "message", "probe", "message", "dock", "unlock", "adjust", "lock", "undock",
        "message", "verify",
    ]  # fmt: skip
    assert all(t.status == "completed" for t in report.tasks[:9]), report.error
    verify = report.tasks[9]
    assert verify.residual is not None
    assert verify.tolerance is not None
    within = (
        verify.residual.position_m <= verify.tolerance.position_m
        and verify.residual.rotation_rad <= verify.tolerance.rotation_rad
    )
    assert verify.status == ("completed" if within else "failed")
    assert report.status == verify.status
    if not within:
        assert verify.error is not None
        assert "measured out of tolerance" in verify.error
    for task in report.tasks:
        if task.type in ("dock", "adjust"):
            assert task.iterations is not None
            assert task.residual is not None
            assert task.residual.position_m <= A_P
            assert task.residual.rotation_rad <= A_R
            assert task.truth_residual is not None
            # U(P) at the capto, 152 mm from the reflector at 4 m, the 1.5 s window
            assert task.decision_rule == "simple"
            assert task.uncertainty is not None
            assert 50e-6 < task.uncertainty.position_m < 65e-6
            assert task.uncertainty.window_s == 1.5
    assert report.modules_left == []  # locked and released
    assert report.tasks[1].saved == ["hexapod-1.as-found"]
    assert report.tasks[3].saved == ["T_c2_capto.docking"]  # a check: the calibration stays
    assert verify.truth_verified is not None
    assert [c.name for c in report.calibrations] == [
        "T_world_base", "T_flange_reflector", "T_capto_reflector", "T_c2_capto"
    ]  # fmt: skip
    assert report.nominal_relations == []
    assert all(c.uncertainty_k2 is not None for c in report.calibrations[2:])
    assert read_report(result.report_path) == report


def test_the_adjust_leaves_the_module_at_rest_where_the_released_module_stays(
    hexapod: tuple[Cell, RunResult], tmp_path: Path, calibrated_store: Path
) -> None:
    """The rest under soft servo is where the module stays once the chuck opens: the lock
    brakes it there and the undock leaves it within the brake's shift. The thesis's adjust
    (rest-rounds 0) on the same cell locks the module wound up, and the undock lets the
    wind-up spring back (a hexapod: Coulomb force over stiffness, 20 µm per axis)."""
    cell, result = hexapod
    report = result.report
    adjust, undock, verify = (report.tasks[i] for i in (5, 7, 9))
    assert adjust.rest is not None
    assert 1 <= adjust.rest.rounds <= 5
    assert adjust.residual == adjust.rest.residual  # what the task leaves is the rest
    assert adjust.rest.residual.position_m <= 30e-6
    assert adjust.rest.residual.rotation_rad <= 300e-6
    assert adjust.truth_residual == adjust.rest.truth_residual
    assert undock.truth_residual == verify.truth_verified  # nothing moved it after the chuck
    notes = [e.text for e in cell.recorder.of(ControllerNote) if e.run_id == report.run_id]
    assert any("at rest under soft servo" in n and "within tolerance" in n for n in notes)
    assert any("soft servo off: hexapod-1 locked at rest" in n for n in notes)
    run = report.run_id
    released = pose_error(TRUE_CAPTO[run, "adjust-hexapod"], TRUE_CAPTO[run, "undock-hexapod"])
    assert released.position_m < 10e-6
    assert released.rotation_rad < 80e-6  # the brake's shift, 10 µrad per axis, and SoftDeact

    thesis = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    _record_true_capto(thesis)
    text = HEXAPOD.read_text(encoding="utf-8").replace('rest-rounds="4"', 'rest-rounds="0"')
    plain = thesis.run(thesis.load(text, tmp_path / "hexapod.xml"), allow_nominal=False).report
    thesis.close()
    assert plain.tasks[5].rest is None
    run = plain.run_id
    wound = pose_error(TRUE_CAPTO[run, "adjust-hexapod"], TRUE_CAPTO[run, "lock-hexapod"])
    sprang = pose_error(TRUE_CAPTO[run, "lock-hexapod"], TRUE_CAPTO[run, "undock-hexapod"])
    assert wound.position_m < 10e-6  # the brake alone shifts it by a few µm
    assert sprang.position_m > 15e-6


def test_the_journal_holds_every_iteration_as_the_events_show_it(
    hexapod: tuple[Cell, RunResult],
) -> None:
    cell, result = hexapod
    run_id = result.report.run_id
    journal = cell.store.iterations(run_id)
    events = [e for e in cell.recorder.of(CompensationIteration) if e.run_id == run_id]
    assert len(journal) == len(events) > 0
    for row, event in zip(journal, events, strict=True):
        assert (row.task_index, row.iteration) == (event.task_index, event.iteration)
        assert row.eps_p_m == event.eps_p_m
        assert row.eps_r_rad == event.eps_r_rad
        assert row.u_p_m is not None
        assert row.u_p_m == event.uncertainty_position_m
        assert row.u_r_rad == event.uncertainty_rotation_rad
        assert pose_error(row.V, event.V.to_pose()).position_m < 1e-9
        if row.S is None:  # the step that ended the loop commanded nothing: S is R
            assert event.S == event.R
        else:
            assert pose_error(row.S, event.S.to_pose()).position_m < 1e-9
        assert row.L is not None
        assert pose_error(row.L, event.L.to_pose()).position_m < 1e-9
    # the last step of every loop converged and commands nothing
    for task_index in {row.task_index for row in journal}:
        rows = [r for r in journal if r.task_index == task_index]
        assert rows[-1].status == LoopStatus.CONVERGED.value
        assert rows[-1].S is None
        assert all(r.S is not None for r in rows[:-1])
        report = result.report.tasks[task_index]
        assert report.iterations == len(rows) - 1
    tasks = cell.store.tasks(run_id)
    assert [t.status for t in tasks] == [t.status for t in result.report.tasks]
    assert [t.status for t in tasks][:9] == ["completed"] * 9
    assert cell.store.run(run_id).status == result.report.status


def test_the_events_tell_the_whole_run_in_order(hexapod: tuple[Cell, RunResult]) -> None:
    cell, result = hexapod
    run_id = result.report.run_id
    events = [e for e in cell.recorder.events if getattr(e, "run_id", None) == run_id]
    assert isinstance(events[0], RunStarted)
    assert isinstance(events[-1], RunFinished)
    assert events[-1].status == result.report.status  # the verification decides
    started = [e.task_index for e in events if isinstance(e, TaskStarted)]
    finished = [e.task_index for e in events if isinstance(e, TaskFinished | TaskFailed)]
    assert started == finished == list(range(10))
    start = events[0]
    assert [t.kind for t in start.tasks][5] == "adjust"
    assert start.tasks[5].subject == "hexapod-1"
    assert start.tasks[5].sourceline == 34
    assert start.calibration.startswith("T_world_base #")
    assert start.simulated
    saved = [e for e in events if isinstance(e, PoseSaved)]
    assert [(e.kind, e.name, e.subject) for e in saved] == [
        ("location", "hexapod-1.as-found", "hexapod-1"),
        ("calibration", "T_c2_capto.docking", "hexapod-1"),
    ]
    # the bus carries no host paths: the report relative to the runs folder, the file's name
    assert result.report_path == result.report_path.parents[1] / events[-1].report
    assert start.task_file == "hexapod.xml"
    for event in events:  # every event survives the wire
        assert decode(encode(event), ControllerEvent).root == event


def test_a_plant_refusal_fails_the_task_with_the_interlock_reason(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    sequence = TaskSequence(
        source=tmp_path / "unlock.xml",
        sha256="0" * 64,
        tasks=(UnlockTask(id="unlock", module="hexapod-1", sourceline=3),),
    )
    result = cell.run(sequence)
    task = result.report.tasks[0]
    assert result.report.status == "failed"
    assert task.status == "failed"
    assert "plc/p1" in task.error
    assert "not on hexapod-1; dock it first" in task.error
    faults = cell.store.faults(result.report.run_id)
    assert [(f.device, f.code) for f in faults] == [("plc/p1", "interlock")]
    assert cell.recorder.of(DeviceFault)[0].code == "interlock"
    assert cell.clients.robot.stops >= 1  # every failure ends in a controlled stop


def test_the_loop_gives_up_at_its_iteration_limit(tmp_path: Path) -> None:
    """Guarded acceptance 2 µm inside U(P) = 56 µm: decidable, but not within two steps."""
    cell = Cell(tmp_path / "runs")
    text = """<?xml version="1.0"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <references>
    <location id="here"><position x="4100" y="-100" z="100"/>
      <quaternion q0="0" q1="0" q2="1" q3="0"/></location>
  </references>
  <sequence>
    <move id="tight" to="here" point="flange" compensated="true" speed="100"
          position-tolerance="0.058" decision-rule="guarded" max-iterations="2"/>
  </sequence>
</tasks>"""
    result = cell.run(cell.load(text, tmp_path / "tight.xml"))
    task = result.report.tasks[0]
    assert task.status == "failed"
    assert "no convergence after 2 steps" in task.error
    assert task.iterations == 2
    assert task.decision_rule == "guarded"
    assert task.uncertainty.position_m < 58e-6  # decidable: validation let it through
    steps = cell.store.iterations(result.report.run_id, 0)
    assert task.residual.position_m == steps[-1].eps_p_m  # the last measured, not the one before
    failed = cell.recorder.of(TaskFailed)[0]
    assert failed.code == LoopStatus.ITERATION_LIMIT.value
    assert cell.clients.robot.stops >= 1


def _lose_on(cell: Cell, device: str, task_index: int, iteration: int = 0) -> None:
    def hook(event: Message) -> None:
        if (
            isinstance(event, CompensationIteration)
            and event.task_index == task_index
            and event.iteration == iteration
            and device not in cell.clients.faults.lost
        ):
            cell.clients.lose(device)

    cell.recorder.hooks.append(hook)


def test_a_device_lost_mid_adjust_fails_the_run_and_stops_the_robot(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    _lose_on(cell, "tracker/t1", task_index=5)
    stops_before = cell.clients.robot.stops
    core = hexapod_core(tmp_path)
    result = cell.run(cell.load(core))
    report = result.report
    assert report.status == "failed"
    adjust = report.tasks[5]
    assert adjust.status == "failed"
    assert "tracker/t1" in adjust.error
    assert [t.status for t in report.tasks[6:]] == ["not_run", "not_run"]
    assert cell.clients.robot.stops > stops_before
    run_id = report.run_id
    faults = cell.store.faults(run_id)
    assert ("tracker/t1", "lost", 5) in [(f.device, f.code, f.task_index) for f in faults]
    # The journal is consistent: every started task ended, and nothing after the failure.
    assert [t.status for t in cell.store.tasks(run_id)] == ["completed"] * 5 + ["failed"]
    with sqlite3.connect(cell.store.path) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    # Stopped between unlock and lock, the controller locked the module where it stands.
    assert cell.clients.world.modules["hexapod-1"].locked
    [left] = report.modules_left
    assert (left.module, left.docked, left.locked, left.locked_by_controller) == (
        "hexapod-1",
        True,
        True,
        True,
    )
    assert "docked and locked where it stood when the run stopped: undock it" in left.action
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert "hexapod-1 locked where it stands: the run stopped while it was unlocked" in notes
    # The run resumes at the adjust once the tracker is back, with the module unlocked again.
    cell.clients.faults.lost.clear()
    cell.recorder.hooks.clear()
    resumed = cell.run(cell.load(core), resume=run_id)
    assert resumed.report.status == "completed", resumed.report.error
    assert resumed.report.run_id == run_id
    assert [t.status for t in resumed.report.tasks] == ["completed"] * 8
    assert resumed.report.tasks[5].residual.position_m <= A_P
    assert resumed.report.modules_left == []
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert "hexapod-1 was locked when the run stopped; unlocking it again" in notes
    assert [t.attempt for t in cell.store.tasks(run_id)][5] == 2
    started = [e for e in cell.recorder.of(RunStarted) if e.run_id == run_id]
    assert started[-1].first_task == 5


def test_a_module_that_cannot_be_locked_is_reported_unlocked(tmp_path: Path) -> None:
    """The PLC vanishes mid-adjust: the module stays docked and unlocked, and the report and
    the summary say so, with what the operator must do."""
    cell = Cell(tmp_path / "runs")
    _lose_on(cell, "plc/p1", task_index=5)
    result = cell.run(cell.load(HEXAPOD))
    assert result.report.status == "failed"
    assert not cell.clients.world.modules["hexapod-1"].locked
    [left] = result.report.modules_left
    assert left.locked is None  # the lost PLC cannot say
    assert not left.locked_by_controller
    assert "whether it is locked is unknown" in left.action
    assert "check its locked.hexapod-1 sensor before the chuck is opened" in left.action
    notes = [e.text for e in cell.recorder.of(ControllerNote) if e.level == "warning"]
    assert any(n.startswith("could not lock hexapod-1 after the stop") for n in notes)


def test_the_approach_beyond_the_travel_is_refused_before_it_moves(tmp_path: Path) -> None:
    """The reference turned 177° (radians read as degrees), past what validation saw: the
    controller's own check refuses the approach, and the module is locked where it was."""
    cell = Cell(tmp_path / "runs")
    sequence = cell.load(HEXAPOD)
    [reference] = sequence.references.locations
    turned = reference.pose.to_pose() @ Pose.from_rotvec([0, 0, 0], [0, 0, math.radians(-177)])
    wrong = reference.model_copy(update={"pose": PoseModel.from_pose(turned)})
    references = sequence.references.model_copy(update={"locations": (wrong,)})
    sequence = sequence.model_copy(update={"references": references})
    world = cell.clients.world
    result = cell.run(sequence)
    adjust = result.report.tasks[5]
    assert adjust.status == "failed"
    assert "the approach would take hexapod-1 beyond its travel" in adjust.error
    assert "rz -3.0" in adjust.error  # where the tracker sees it going, in the file's unit
    assert "(±0.08727 rad)" in adjust.error
    assert "nothing moved" in adjust.error
    failed = cell.recorder.of(TaskFailed)[-1]
    assert failed.code == "travel"
    assert adjust.iterations is None  # the loop never started
    assert world.modules["hexapod-1"].locked
    assert result.report.modules_left[0].locked_by_controller


MOVE_B = """<?xml version="1.0"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <references>
    <location id="b"><position x="4040" y="-60" z="-210"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/></location>
  </references>
  <sequence>
    <move id="to-b" to="b" point="c2" compensated="true"/>
  </sequence>
</tasks>"""


def test_the_tracker_states_the_model_U_is_computed_from(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    result = cell.run(cell.load(MOVE_B, tmp_path / "b.xml"))
    move = result.report.tasks[0]
    assert move.status == "completed", move.error
    assert move.uncertainty is not None
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert not any("states no uncertainty model" in n for n in notes)


def test_a_tracker_that_states_no_model_is_taken_at_its_datasheet(tmp_path: Path) -> None:
    """A tracker agent of protocol 1.3 has no ``uncertainty`` verb."""
    cell = Cell(tmp_path / "runs")

    def refused(timeout_s: float = 5.0) -> None:
        raise DeviceRefused("tracker/t1", "bad_request", "no command 'uncertainty'")

    cell.clients.tracker.uncertainty_model = refused  # type: ignore[method-assign]
    result = cell.run(cell.load(MOVE_B, tmp_path / "b.xml"))
    move = result.report.tasks[0]
    assert move.status == "completed", move.error
    assert move.uncertainty is not None  # from the LTD800's datasheet
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert any(
        "the tracker states no uncertainty model" in n and "LTD800 datasheet" in n for n in notes
    )


def test_the_operator_abort_stops_the_robot_and_ends_the_run_aborted(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    executor = cell.executor(cell.load(hexapod_core(tmp_path)))

    def hook(event: Message) -> None:
        if isinstance(event, CompensationIteration) and event.task_index == 3:
            executor.watchdog.abort("aborted by the operator (Ctrl-C)")

    cell.recorder.hooks.append(hook)
    executor.prepare()
    result = executor.run()
    assert result.report.status == "aborted"
    dock = result.report.tasks[3]
    assert dock.status == "aborted"
    assert "Ctrl-C" in dock.error
    assert cell.clients.robot.stops >= 1
    assert result.report_path.exists()
    assert cell.store.run(result.report.run_id).status == "aborted"


def test_the_e_stop_aborts_the_run(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")

    def hook(event: Message) -> None:
        if isinstance(event, CompensationIteration) and event.task_index == 3:
            cell.clients.press_estop("light curtain")

    cell.recorder.hooks.append(hook)
    result = cell.run(cell.load(hexapod_core(tmp_path)))
    assert result.report.status == "aborted"
    assert "light curtain" in result.report.tasks[3].error


def test_the_e_stop_mid_adjust_brakes_the_module_and_says_so(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")

    def hook(event: Message) -> None:
        if isinstance(event, CompensationIteration) and event.task_index == 5:
            cell.clients.press_estop("light curtain")

    cell.recorder.hooks.append(hook)
    result = cell.run(cell.load(HEXAPOD))
    assert result.report.status == "aborted"
    cell.clients.world.step(0.5)  # the brake's 0.2 s
    assert cell.clients.world.modules["hexapod-1"].locked  # the PLC dropped unlock
    [left] = result.report.modules_left
    assert "the e-stop dropped the PLC's outputs" in left.action
    assert "confirm locked.hexapod-1 before the chuck is opened" in left.action


def test_a_broken_beam_mid_adjust_pauses_the_loop_and_converges(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    sim_times: list[float] = []

    def hook(event: Message) -> None:
        if isinstance(event, CompensationIteration) and event.task_index == 5:
            sim_times.append(cell.clients.world.t_s)
            if event.iteration == 0:
                cell.clients.world.tracker.break_beam(1.0)

    cell.recorder.hooks.append(hook)
    result = cell.run(cell.load(hexapod_core(tmp_path)))
    assert result.report.status == "completed", result.report.error
    adjust = result.report.tasks[5]
    assert adjust.residual.position_m <= A_P
    notes = [e.text for e in cell.recorder.of(ControllerNote) if e.task_index == 5]
    assert any(text.startswith("tracker beam broken") for text in notes), notes
    assert any(text.startswith("beam re-acquired") for text in notes), notes
    # The window that saw the break was thrown away: the next step was measured only once
    # the beam was back (the break lasts 1 s, re-acquiring takes the tracker longer).
    reacquire_s = cell.clients.world.tracker.spec.reacquire_s
    assert sim_times[1] - sim_times[0] > 1.0 + reacquire_s
    steps = cell.store.iterations(result.report.run_id, 5)
    assert len(steps) == len(sim_times)
    assert steps[-1].eps_p_m <= A_P


def test_a_task_that_cannot_run_on_this_cell_is_refused_before_anything_moves(
    tmp_path: Path,
) -> None:
    cell = Cell(tmp_path / "runs")
    cell.description = cell.description.model_copy(update={"drill": None})
    text = (TASKS / "drill.xml").read_text(encoding="utf-8")
    start = text.index("    <!-- the bushing tip")
    text = text[:start] + text[text.index("  </references>") :]
    sequence = cell.load(text, tmp_path / "drill.xml")
    executor = cell.executor(sequence)
    with pytest.raises(SetupError, match=r"drill\.xml:\d+: drill 'drill-h1': T_capto_bushing"):
        executor.prepare()
    assert cell.store.runs() == []


def test_the_drill_presses_feeds_and_watches_the_bushing(
    tmp_path: Path, calibrated_store: Path
) -> None:
    cell = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    text = (TASKS / "drill.xml").read_text(encoding="utf-8")
    start = text.index('    <drill id="drill-h2"')
    end = text.index('    <message id="remove-drill">')
    one_hole = (text[:start] + text[end:]).replace('holes="h1 h2 h3 h4"', 'holes="h1"')
    result = cell.run(cell.load(one_hole, tmp_path / "one-hole.xml"), allow_nominal=False)
    assert result.report.status == "completed", result.report.error
    verify = result.report.tasks[-1]
    assert [item.name for item in verify.verified] == ["h1"]
    assert verify.verified[0].measured.position_m <= 1e-4
    assert verify.verified[0].truth is not None
    drill = result.report.tasks[3]
    assert drill.type == "drill"
    assert drill.residual.position_m <= A_P
    assert drill.truth_hole_position_error_m is not None
    deviations = cell.recorder.of(DeviationSample)
    assert len(deviations) > 50  # the feed is watched at the tracker's rate
    assert all(d.point == "bushing" and d.task_id == "drill-h1" for d in deviations)
    worst = max(pose_error(d.B.to_pose(), d.L.to_pose()).position_m for d in deviations)
    assert worst < 3e-4
    (hole,) = cell.recorder.of(HoleDrilled)
    assert (hole.frame, hole.hole) == ("frame-1", "h1")
    assert hole.planned_m == pytest.approx((0.05, 0.04, 0.0))
    assert hole.error_m < 5e-3
    holes = cell.clients.world.drilled_holes
    assert [h.hole_id for h in holes] == ["h1"]
    assert cell.clients.sim.actions[1:3] == [("mount_tool", "drill"), ("mount_reflector", "c2")]
    assert "drill" in cell.clients.robot.tools


def test_a_calibration_is_saved_and_used_by_the_next_run(tmp_path: Path) -> None:
    cell = Cell(tmp_path / "runs")
    text = (TASKS / "calibrate.xml").read_text(encoding="utf-8").replace('poses="10"', 'poses="8"')
    result = cell.run(cell.load(text, tmp_path / "calibrate.xml"), allow_nominal=False)
    assert result.report.status == "completed", result.report.error
    calibrate = result.report.tasks[1]
    assert calibrate.saved == ["T_world_base", "T_flange_reflector"]
    assert calibrate.iterations == 8
    assert calibrate.residual.position_m < 1e-3
    saved = cell.store.latest_calibration("T_world_base")
    assert saved is not None
    assert saved.detail["mount"] == "c2"
    assert saved.detail["poses"] == 8
    truth = cell.clients.world.truth.T_world_base
    nominal = cell.description.robot.base.to_pose()
    # closer to the truth than the nominal floor layout
    assert pose_error(saved.pose, truth).position_m < pose_error(nominal, truth).position_m
    again = cell.run(cell.load(hexapod_core(tmp_path)), allow_nominal=False)
    assert again.report.status == "completed", again.report.error
    assert "T_world_base" in [c.name for c in again.report.calibrations]
    assert "T_world_base #" in cell.recorder.of(RunStarted)[-1].calibration


def test_a_plug_in_task_runs_with_its_own_handler(tmp_path: Path) -> None:
    from tests.controller.plugin import CountHandler, CountTask

    cell = Cell(tmp_path / "runs")
    registry = cell.registry()
    registry.register(TaskType(CountTask, CountHandler, origin="test"))
    text = """<?xml version="1.0"?>
<tasks xmlns="urn:cell:tasks:1" xmlns:t="urn:test:cell-tasks:1" version="1">
  <sequence><t:count id="three" to="3"/></sequence>
</tasks>"""
    path = tmp_path / "count.xml"
    path.write_text(text)
    from cell import taskxml

    sequence = taskxml.load(path, registry=registry)
    result = cell.run(sequence, registry=registry)
    assert result.report.status == "completed"
    assert result.report.tasks[0].type == "{urn:test:cell-tasks:1}count"
    assert result.report.tasks[0].iterations == 3


def test_registry_default_has_no_controller_handlers_until_bound() -> None:
    registry = TaskRegistry.default()
    from cell.tasks import ProbeTask, TaskTypeError

    with pytest.raises(TaskTypeError, match="no handler is bound"):
        registry.handler_for(ProbeTask(target="hexapod-1", save_as="x"), 0)


def test_a_beam_break_pauses_the_loops_clock(tmp_path: Path) -> None:
    """A 5 s outage inside a loop allowed 4 s: the wait is not counted against it."""
    cell = Cell(tmp_path / "runs")

    def hook(event: Message) -> None:
        if isinstance(event, CompensationIteration) and event.iteration == 0:
            cell.clients.world.tracker.break_beam(5.0)

    cell.recorder.hooks.append(hook)
    text = """<?xml version="1.0"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <references>
    <location id="b"><position x="4040" y="-60" z="-210"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/></location>
  </references>
  <sequence>
    <move id="to-b" to="b" point="c2" compensated="true" timeout="4" position-tolerance="0.02"
          window="0.5"/>
  </sequence>
</tasks>"""
    result = cell.run(cell.load(text, tmp_path / "pause.xml"))
    move = result.report.tasks[0]
    assert move.status == "completed", move.error
    assert move.iterations >= 1
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert any(text.startswith("beam re-acquired after") for text in notes), notes


def test_a_run_stopped_before_the_lock_locks_the_module_and_ends_the_rests_soft_servo(
    tmp_path: Path, calibrated_store: Path
) -> None:
    """The adjust leaves the robot soft, holding the module at rest, for the lock; a run
    stopped before its lock (the operator's abort as the lock starts) locks the module where
    it rests, turns the soft servo off and says so."""
    cell = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    world = cell.clients.world
    executor = cell.executor(cell.load(HEXAPOD), allow_nominal=False)

    def abort_at_the_lock(event: Message) -> None:
        if isinstance(event, TaskStarted) and event.task_id == "lock-hexapod":
            executor.watchdog.abort("the operator stopped the run")

    cell.recorder.hooks.append(abort_at_the_lock)
    executor.prepare()
    report = executor.run().report
    cell.close()
    adjust, lock = report.tasks[5], report.tasks[6]
    assert adjust.status == "completed", adjust.error
    assert adjust.rest is not None
    assert lock.status == "aborted"
    notes = [e.text for e in cell.recorder.of(ControllerNote)]
    assert "soft servo off: hexapod-1 the run ended before its lock" in notes
    assert world.robot.softness_percent.max() < 1e-9  # SoftDeact (its ramp ends at 1e-13)
    assert world.modules["hexapod-1"].locked
    [left] = report.modules_left
    assert left.module == "hexapod-1"
    assert left.locked_by_controller
