"""The path task's checks before anything moves: waypoints, targets, cut, tool, reach."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell import taskxml
from cell.celldesc import load_cell
from cell.reachability import default_inverse_kinematics
from cell.tasks import Environment

MACHINING = Path(__file__).resolve().parents[1] / "cell" / "data" / "machining_cell.toml"

FILE = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="mm">
  <sequence>
{before}    <polyline id="cut" point="tcp" speed="28.7" {attributes}>
{waypoints}
{targets}    </polyline>
  </sequence>
</tasks>
"""


def _waypoints(ys, element="waypoint") -> str:
    return "\n".join(
        f'      <{element}><position x="2400" y="{y}" z="-460"/>'
        f'<quaternion q0="0" q1="0" q2="1" q3="0"/></{element}>'
        for y in ys
    )


def _problems(tmp_path, *, before="", attributes="", ys=(60, 30, 0, -30), targets=""):
    path = tmp_path / "path.xml"
    path.write_text(
        FILE.format(before=before, attributes=attributes, waypoints=_waypoints(ys), targets=targets)
    )
    environment = Environment.for_cell(load_cell(MACHINING), None, default_inverse_kinematics())
    result = taskxml.validate(path, environment=environment)
    return result, [p.message for p in result.problems if p.severity == "error"]


def test_a_path_on_the_machining_cell_validates(tmp_path):
    result, errors = _problems(tmp_path, attributes='cut-from="2" cut-to="3" spindle="true"')
    assert errors == []
    (task,) = result.sequence.tasks
    assert task.cut == (1, 2)
    assert len(task.waypoints) == 4
    assert task.summary() == "tcp through 4 points at 1722 mm/min"


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"ys": (60,)}, "<polyline>: Missing child element(s). Expected is ( waypoint )"),
        ({"attributes": 'cut-from="3" cut-to="2"'}, "1 ≤ cut-from < cut-to ≤ 4"),
        ({"targets": _waypoints((0, 1), "target") + "\n"}, "4 <waypoint> and 2 <target>"),
        ({"ys": (60, 60, 0)}, "point 2 is where point 1 is"),
        (
            {"ys": (60, 3000)},
            "point 2 (line 6) for tcp, at (2400.0, 3000.0, -460.0 mm) in world, is out of the "
            "robot's reach",
        ),
        (
            {
                "before": '    <message id="m"><text>drill</text>'
                '<simulate action="unmount-tool"/>'
                '<simulate action="mount-tool" tool="drill"/></message>\n',
                "attributes": 'spindle="true"',
            },
            "controls the spindle's cutter tip, but line 4 put the drill in the chuck",
        ),
    ],
)
def test_what_a_path_cannot_be(tmp_path, kwargs, expected):
    _, errors = _problems(tmp_path, **kwargs)
    assert any(expected in e for e in errors), errors


def test_a_short_pause_is_warned_about(tmp_path):
    result, errors = _problems(tmp_path, attributes='pause="0.2"')
    assert errors == []
    assert any("too short to synchronise" in p.message for p in result.problems)
