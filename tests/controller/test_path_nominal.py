"""A path or ballbar task rests on the relations a compensated motion of its point does: a
run that would use them nominal is refused before it starts, unless ``--allow-nominal``."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.controller.executor import NominalRefusedError
from tests.controller.harness import Cell

TASKS = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="mm">
  <sequence>
    <ballbar id="bb" radius="50" circles="1" speed="16.667" realtime="{realtime}">
      <position x="4000" y="-100" z="-250"/>
    </ballbar>
  </sequence>
</tasks>
"""


@pytest.mark.parametrize(
    ("realtime", "nominal"),
    [("path", {"T_world_base", "T_flange_reflector", "T_c2_capto"}), ("off", {"T_world_base"})],
)
def test_a_ballbar_on_an_uncalibrated_cell_is_refused_naming_what_it_would_use_nominal(
    tmp_path: Path, realtime: str, nominal: set[str]
) -> None:
    cell = Cell(tmp_path / "runs")
    try:
        sequence = cell.load(TASKS.format(realtime=realtime), tmp_path / "ballbar.xml")
        with pytest.raises(NominalRefusedError) as refused:
            cell.executor(sequence, allow_nominal=False).prepare()
        message = str(refused.value)
        named = {n for n in ("T_world_base", "T_flange_reflector", "T_c2_capto") if n in message}
        assert named == nominal, message
        assert "--allow-nominal" in message
        cell.executor(sequence, allow_nominal=True).prepare()  # the operator allows it
    finally:
        cell.close()
