"""The calibration tasks and the verification, on the in-process simulated cell."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import pytest
from rich.console import Console

from cell.controller.executor import NominalRefusedError, RunResult
from cell.controller.progress import Progress
from cell.geometry import pose_error
from tests.controller.harness import TASKS, Cell, calibrated_copy

CALIBRATIONS = {
    "calibrate-adapter": "T_capto_reflector",
    "calibrate-frame": "T_capto_frame",
    "calibrate-chuck": "T_c2_capto",
    "calibrate-bushing": "T_reflector_bushing",
}


@pytest.fixture(scope="module")
def unbiased(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Cell, RunResult]]:
    """tasks/calibrate.xml on a cell whose tracker has no session bias, so that the true
    relation is the one the calibrations measure: with it, each absorbs the tracker's
    constant orientation bias, which then cancels wherever the relation is used."""
    cell = Cell(tmp_path_factory.mktemp("unbiased") / "runs")
    errors = cell.description.sim.errors.model_copy(update={"tracker_bias": 0.0})
    sim = cell.description.sim.model_copy(update={"errors": errors})
    cell.description = cell.description.model_copy(update={"sim": sim})
    cell.clients = type(cell.clients).for_cell(cell.description)
    result = cell.run(cell.load(TASKS / "calibrate.xml"), allow_nominal=False)
    assert result.report.status == "completed", result.report.error
    yield cell, result
    cell.close()


@pytest.mark.parametrize("kind", sorted(CALIBRATIONS))
def test_each_calibration_recovers_the_truth_within_its_stated_uncertainty(
    unbiased: tuple[Cell, RunResult], kind: str
) -> None:
    cell, result = unbiased
    (task,) = [t for t in result.report.tasks if t.type == kind]
    assert task.saved == [CALIBRATIONS[kind]]
    assert task.uncertainty_k2 is not None
    assert task.truth_residual is not None
    assert task.truth_residual.position_m <= task.uncertainty_k2.position_m
    assert task.truth_residual.rotation_rad <= task.uncertainty_k2.rotation_rad
    saved = cell.store.latest_calibration(CALIBRATIONS[kind])
    assert saved is not None
    assert saved.detail["uncertainty_k2"] == task.uncertainty_k2.model_dump()
    assert saved.residual_position_m is not None
    assert saved.run_id == result.report.run_id


def test_the_adapters_turn_about_and_offset_along_the_capto_axis_come_from_the_ball(
    unbiased: tuple[Cell, RunResult],
) -> None:
    """The two DOF the Capto's indexes cannot give: the face and the flats give them."""
    cell, _ = unbiased
    saved = cell.store.latest_calibration("T_capto_reflector")
    assert saved is not None
    true = cell.clients.world.truth.T_capto_reflector
    nominal = cell.description.tracker.reflector_adapter.to_pose()
    error = saved.pose @ true.inv()  # in the capto's axes
    was = nominal @ true.inv()
    assert abs(error.position[2]) < abs(was.position[2]) or abs(was.position[2]) < 20e-6
    assert abs(error.rotation.as_rotvec()[2]) < 0.5e-3
    assert saved.detail["points"] == 12 + 3 * 6


def test_the_calibration_docking_leaves_the_module_where_it_was(tmp_path: Path) -> None:
    """calibrate-chuck method="dock" (thesis 6.4) clamps a locked module: it springs back on
    release to within 1 µm and 10 µrad (the Capto's clamping repeatability, 2 µm / 10 µrad
    1σ, `sim.errors.capto_repeatability`, is what may remain)."""
    cell = Cell(tmp_path / "runs")
    world = cell.clients.world
    before = world.modules["hexapod-1"].T_world_capto
    text = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <sequence>
    <message id="to-hexapod"><text>hexapod</text>
      <simulate action="mount-reflector" body="hexapod-1"/></message>
    <probe id="probe" target="hexapod-1" save-as="hexapod-1.before"/>
    <message id="to-c2"><text>c2</text><simulate action="mount-reflector" body="c2"/></message>
    <calibrate-chuck id="chuck" module="hexapod-1" at="hexapod-1.before"/>
  </sequence>
</tasks>
"""
    result = cell.run(cell.load(text, tmp_path / "dock.xml"))
    assert result.report.status == "completed", result.report.error
    moved = pose_error(before, world.modules["hexapod-1"].T_world_capto)
    assert moved.position_m < 1e-6
    assert moved.rotation_rad < 10e-6
    saved = cell.store.latest_calibration("T_c2_capto")
    assert saved is not None
    assert saved.detail["method"].startswith("thesis 6.4, eq. 6.19")
    assert saved.detail["module_shift_position_m"] < 1e-4  # the re-probe: two acquisitions
    assert world.reflector_on == "hexapod-1"


def test_a_drill_of_another_depth_than_the_bushing_was_set_for_is_refused(
    tmp_path: Path, calibrated_store: Path
) -> None:
    cell = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    text = (TASKS / "drill.xml").read_text(encoding="utf-8")
    text = text.replace(
        '<hole id="h1" diameter="6" depth="3">', '<hole id="h1" diameter="6" depth="5">'
    )
    executor = cell.executor(cell.load(text, tmp_path / "deep.xml"), allow_nominal=False)
    with pytest.raises(NominalRefusedError) as refused:
        executor.prepare()
    message = str(refused.value)
    assert "drill 'drill-h1' would use T_reflector_bushing nominal" in message
    assert "it was calibrated for holes of 3 mm, this one is 5 mm deep" in message
    assert "<calibrate-bushing>" in message
    assert "drill-h2" not in message  # the 3 mm holes have their calibration
    assert cell.store.runs()[-1].task_file.endswith("calibrate.xml")  # nothing ran


VERIFY = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="mm">
  <references>
    <location id="hexapod-1.plan" module="hexapod-1">
      <position x="4000.000" y="350.000" z="-300.000"/>
      <quaternion q0="0" q1="0" q2="0" q3="1"/>
    </location>
  </references>
  <sequence>
    <message id="to-hexapod"><text>hexapod</text>
      <simulate action="mount-reflector" body="hexapod-1"/></message>
    <probe id="probe" target="hexapod-1" save-as="hexapod-1.here"/>
    <verify id="where-it-is" module="hexapod-1" against="hexapod-1.here"/>
    <verify id="where-it-belongs" module="hexapod-1" against="hexapod-1.plan"/>
  </sequence>
</tasks>
"""


def test_a_verification_out_of_tolerance_fails_the_run_with_figure_and_tolerance(
    tmp_path: Path, calibrated_store: Path
) -> None:
    cell = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    result = cell.run(cell.load(VERIFY, tmp_path / "verify.xml"), allow_nominal=False)
    report = result.report
    here, plan = report.tasks[2], report.tasks[3]
    assert here.status == "completed"  # against its own probe: within tolerance
    assert here.residual is not None
    assert here.residual.position_m < 50e-6
    assert report.status == "failed"
    assert plan.status == "failed"
    assert "measured out of tolerance: hexapod-1" in plan.error
    assert "(tolerance 50 µm / 500 µrad)" in plan.error
    assert plan.residual is not None
    assert plan.residual.position_m > 50e-6  # the module stands where it was set by hand
    assert plan.truth_verified is not None
    assert plan.truth_verified.position_m > 50e-6
    assert [i.within_tolerance for i in plan.verified] == [False]
    assert "verify 'where-it-belongs'" in report.error
    out = io.StringIO()
    Progress(Console(file=out, width=160), live=False).summary(report)
    text = out.getvalue()
    assert "✗" in text  # the true figure out of tolerance, beside the measured one
    assert "true: simulation ground truth" in text


GUARDED = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="mm">
  <sequence>
    <message id="to-hexapod"><text>hexapod</text>
      <simulate action="mount-reflector" body="hexapod-1"/></message>
    <probe id="probe" target="hexapod-1" save-as="hexapod-1.here"/>
    <verify id="simple" module="hexapod-1" against="hexapod-1.here" position-tolerance="0.02"/>
    <verify id="guarded" module="hexapod-1" against="hexapod-1.here" position-tolerance="0.02"
            decision-rule="guarded"/>
  </sequence>
</tasks>
"""


def test_a_verification_states_U_and_its_decision_rule_and_guarded_needs_eps_plus_U(
    tmp_path: Path, calibrated_store: Path
) -> None:
    cell = Cell(calibrated_copy(calibrated_store, tmp_path / "runs"))
    result = cell.run(cell.load(GUARDED, tmp_path / "guarded.xml"), allow_nominal=False)
    simple, guarded = result.report.tasks[2], result.report.tasks[3]
    assert simple.status == "completed", simple.error  # ε of the same state, well within
    assert simple.decision_rule == "simple"
    assert simple.uncertainty is not None
    assert simple.residual is not None
    lever = cell.store.latest_calibration("T_capto_reflector")
    assert lever is not None
    assert simple.uncertainty.lever_m == pytest.approx(float((lever.pose.position**2).sum()) ** 0.5)
    assert simple.residual.position_m + simple.uncertainty.position_m > 20e-6  # U(P) > a
    assert guarded.status == "failed"
    assert guarded.decision_rule == "guarded"
    assert guarded.error is not None
    assert "guarded: ε + U(P) ≤ a" in guarded.error
