"""``cell validate`` refuses what the cell cannot do: undecidable tolerances (U(P)), targets
beyond a module's travel, and robot turns beyond the docked excursion (exit 2, file:line)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.celldesc import load_cell
from cell.cli import app
from cell.geometry import Pose
from cell.travel import describe, joint_excess, module_excess

ROOT = Path(__file__).resolve().parent.parent
HEXAPOD = (ROOT / "tasks" / "hexapod.xml").read_text(encoding="utf-8")
ADJUST = '<adjust id="adjust-hexapod"'


def _line_of(start: str) -> int:
    """The line of tasks/hexapod.xml that opens with ``start``."""
    lines = HEXAPOD.splitlines()
    return next(n for n, line in enumerate(lines, 1) if line.strip().startswith(start))


ADJUST_LINE = _line_of(ADJUST)
DOCK_LINE = _line_of('<dock id="dock-hexapod"')
runner = CliRunner()


def validate(tmp_path: Path, text: str, *extra: str) -> tuple[int, list[str]]:
    path = tmp_path / "t.xml"
    path.write_text(text, encoding="utf-8")
    result = runner.invoke(
        app, ["validate", str(path), "--runs-dir", str(tmp_path / "runs"), *extra]
    )
    return result.exit_code, result.stderr.splitlines()


def errors_at(lines: list[str], path: Path, line: int) -> list[str]:
    prefix = f"{path}:{line}: "
    return [x for x in lines if x.startswith(prefix) and ": warning: " not in x]


def adjusted(attributes: str) -> str:
    old = 'position-tolerance="0.03" rotation-tolerance="0.0003" gain="1" timeout="20"/>'
    assert old in HEXAPOD
    return HEXAPOD.replace(old, attributes + "/>")


def test_the_shipped_hexapod_file_validates_with_a_warning_on_U(tmp_path):
    code, lines = validate(tmp_path, HEXAPOD)
    assert code == 0, lines
    [warning] = [x for x in lines if f":{ADJUST_LINE}: warning:" in x]
    assert "is within U(P) = ±0.056" in warning
    assert "a pass by the simple rule" in warning


def test_a_tolerance_below_the_repeatability_is_refused(tmp_path):
    """The issue's 1 µm / 1 µrad: it validated, then the adjust timed out."""
    code, lines = validate(
        tmp_path, adjusted('position-tolerance="0.001" rotation-tolerance="0.000001"')
    )
    assert code == 2
    [error] = errors_at(lines, tmp_path / "t.xml", ADJUST_LINE)
    assert "the cell cannot decide ±0.001 mm / 1e-06 rad" in error
    assert "repeats to ±0.025" in error  # the repeatability at the capto, in mm
    assert "152 mm from the reflector" in error
    assert lines[-1].endswith("1 error; nothing was run")


def test_a_longer_window_is_suggested_where_it_would_do(tmp_path):
    code, lines = validate(tmp_path, adjusted('position-tolerance="0.022" window="0.5"'))
    assert code == 2
    [error] = errors_at(lines, tmp_path / "t.xml", ADJUST_LINE)
    assert "0.5 s window" in error
    assert "window=" in error.split("average longer:")[1]


def test_guarded_acceptance_inside_U_is_refused(tmp_path):
    code, lines = validate(tmp_path, adjusted('decision-rule="guarded"'))
    assert code == 2
    [error] = errors_at(lines, tmp_path / "t.xml", ADJUST_LINE)
    assert "guarded acceptance (ε + U ≤ a) can never accept ±0.05 mm" in error
    code, lines = validate(tmp_path, adjusted('decision-rule="guarded" position-tolerance="0.1"'))
    assert code == 0, lines


def test_radians_in_a_degree_file_go_beyond_the_travel(tmp_path):
    """The issue's file: angle-unit="deg" with radians; its approach turned the docked,
    unlocked hexapod about 175° until the tracker lost the reflector."""
    text = (
        HEXAPOD.replace('angle-unit="rad"', 'angle-unit="deg"')
        .replace('rotation-tolerance="0.0005"', 'rotation-tolerance="0.03"')
        .replace('rotation-tolerance="0.0003"', 'rotation-tolerance="0.03"')
    )
    code, lines = validate(tmp_path, text)
    assert code == 2
    [error] = errors_at(lines, tmp_path / "t.xml", ADJUST_LINE)
    assert "the reference takes hexapod-1 beyond its travel about its installed pose" in error
    assert "rz -176.8° (±5°)" in error  # in the file's unit
    assert 'angle-unit="deg": are its angles in radians?' in error


def test_a_docking_pose_beyond_the_travel_is_refused(tmp_path):
    text = HEXAPOD.replace(
        '<dock id="dock-hexapod" module="hexapod-1" at="hexapod-1.as-found"',
        '<dock id="dock-hexapod" module="hexapod-1" at="hexapod-1.ref"',
    ).replace('<position x="4003.000" y="352.500"', '<position x="4003.000" y="392.500"')
    code, lines = validate(tmp_path, text)
    assert code == 2
    errors = errors_at(lines, tmp_path / "t.xml", DOCK_LINE)
    assert any("the docked pose takes hexapod-1 beyond its travel" in e for e in errors)
    assert any("y -42.5 mm (±25 mm)" in e for e in errors)  # the capto faces world -x


def test_the_robot_may_not_turn_far_from_where_it_docked(tmp_path):
    cell = (ROOT / "cell" / "data" / "default_cell.toml").read_text(encoding="utf-8")
    cell = cell.replace(
        'model = "IRB4400"',
        'model = "IRB4400"\ndocked_joint_excursion_rad = [0.01, 0.01, 0.01, 0.01, 0.01, 0.01]',
    )
    cell_file = tmp_path / "tight.toml"
    cell_file.write_text(cell, encoding="utf-8")
    code, lines = validate(tmp_path, HEXAPOD, "--cell", str(cell_file))
    assert code == 2
    [error] = errors_at(lines, tmp_path / "t.xml", ADJUST_LINE)
    assert "holding hexapod-1, the robot would turn axis" in error
    assert "robot.docked_joint_excursion_rad" in error
    code, lines = validate(tmp_path, HEXAPOD)  # the default excursion admits the file
    assert code == 0


def test_module_travel_is_taken_in_the_installed_capto_frame():
    hexapod = load_cell().module("hexapod-1")
    installed = hexapod.capto.to_pose()
    travel = hexapod.travel_range
    inside = installed @ Pose.from_rotvec([0.02, -0.02, 0.02], [0.0, 0.0, math.radians(4)])
    assert module_excess(installed, inside, travel) == []
    # 30 mm along world +x is 30 mm along the installed capto's -x (turned 180° about z)
    outside = Pose.from_translation([0.03, 0.0, 0.0]) @ installed
    [excess] = module_excess(installed, outside, travel)
    assert (excess.axis, excess.value) == ("x", pytest.approx(-0.03))
    assert describe([excess], "m", "deg") == "x -0.03 m (±0.025 m)"
    [joint] = joint_excess([0.0] * 6, [0, 0, 0, 0.5, 0, 0], [0.35] * 6)
    assert joint.axis == "axis 4"
    assert describe([joint], angle_unit="deg") == "axis 4 28.65° (±20.05°)"
