"""The machining cell's description: the spindle, the optical CMM, the part; its task file."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.bench.mirror import CELL_FILE, contour_task_xml
from cell.celldesc import CellDescriptionError, load_cell
from devices.sim.machining import machining_spec
from devices.sim.truth import resolve_truth
from devices.sim.world import SimWorld

ROOT = Path(__file__).resolve().parents[2]


def test_the_machining_cell_has_its_spindle_cmm_and_part() -> None:
    cell = load_cell(CELL_FILE)
    assert cell.tracker.model == "C-track"
    assert cell.sim.tool == "spindle"
    assert cell.spindle is not None
    assert cell.spindle.tcp is not None
    spec = machining_spec(cell.sim.machining, cell.sim.seed)
    assert (spec.part.radius_m, spec.cutting.feed_force_N) == (2.0, 90.0)
    assert resolve_truth(cell).T_capto_tcp is not None
    world = SimWorld.from_cell(cell)
    assert world.end_effector.tool == "spindle"
    assert "spindle/tcp" in world.body_poses()


def test_a_spindle_needs_its_section(tmp_path: Path) -> None:
    text = CELL_FILE.read_text(encoding="utf-8")
    start, end = text.index("[spindle]"), text.index("[sim]")
    path = tmp_path / "cell.toml"
    path.write_text(text[:start] + text[end:], encoding="utf-8")
    with pytest.raises(CellDescriptionError, match=r"sim.tool = 'spindle' needs a \[spindle\]"):
        load_cell(path)


def test_the_shipped_contour_is_the_generated_one() -> None:
    """tasks/contour.xml is `contour_task_xml` of the machining cell, to the byte."""
    shipped = (ROOT / "tasks" / "contour.xml").read_text(encoding="utf-8")
    assert shipped == contour_task_xml(load_cell(CELL_FILE))
