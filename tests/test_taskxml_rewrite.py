"""``cell correct`` rewrites one path of a task file and keeps the rest as written."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cell import taskxml
from cell.geometry import Pose
from cell.taskxml import TaskFileError
from cell.taskxml.rewrite import replace_path

FILE = """<?xml version="1.0" encoding="UTF-8"?>
<!-- a comment before the root stays -->
<tasks xmlns="urn:cell:tasks:1" version="1" length-unit="{unit}">
  <references>
    <location id="somewhere"><position x="{b}" y="0" z="{b}"/></location>
  </references>
  <sequence>
    <!-- and one in the sequence -->
    <move id="up" to="somewhere" point="tcp"/>
    <polyline id="cut" point="tcp" speed="{speed}" cut-from="2" cut-to="3">
      <waypoint><position x="{a}" y="0" z="0"/></waypoint>
      <waypoint><position x="{b}" y="0" z="0"/></waypoint>
      <waypoint><position x="{c}" y="0" z="0"/></waypoint>
      <waypoint><position x="{d}" y="0" z="0"/></waypoint>
    </polyline>
  </sequence>
</tasks>
"""


@pytest.mark.parametrize(("unit", "scale"), [("mm", 1e3), ("m", 1.0)])
def test_the_path_gets_new_waypoints_targets_and_pass(tmp_path, unit, scale):
    xml = FILE.format(
        unit=unit, speed=30 / scale * 1e-3 * scale, a=0, b=0.1 * scale, c=0.2 * scale, d=0.3 * scale
    ).encode()
    old = [Pose.from_translation([0.1 * k, 0.0, 0.0]) for k in range(4)]
    new = [Pose.from_translation([0.1 * k, 0.002, -0.001]) for k in range(4)]
    out = replace_path(xml, "cut", new, old, 1)
    text = out.decode()
    assert "<!-- a comment before the root stays -->" in text
    assert "<!-- and one in the sequence -->" in text
    assert '<move id="up" to="somewhere" point="tcp"/>' in text
    assert text.count("<waypoint>") == 4
    assert text.count("<target>") == 4
    assert 'correction-pass="1"' in text
    path = tmp_path / "corrected.xml"
    path.write_bytes(out)
    validation = taskxml.validate(path)
    errors = [str(p) for p in validation.problems if p.severity == "error"]
    assert validation.sequence is not None, errors
    polyline = validation.sequence.tasks[1]
    written = np.array([w.pose.position_m for w in polyline.waypoints])
    assert_allclose(written, [p.position for p in new], atol=1e-7)
    kept = np.array([t.pose.position_m for t in polyline.targets])
    assert_allclose(kept, [p.position for p in old], atol=1e-7)
    assert (polyline.cut_from, polyline.cut_to, polyline.correction_pass) == (2, 3, 1)


def test_an_unknown_path_is_named():
    xml = FILE.format(unit="mm", speed=30, a=0, b=100, c=200, d=300).encode()
    with pytest.raises(TaskFileError, match=r"f.xml: 0 <polyline id='other'>; polylines: cut"):
        replace_path(xml, "other", [], [], 1, "f.xml")
