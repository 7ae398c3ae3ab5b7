"""A short ``ballbar`` task through the real agents: ``cell execute`` starts the Bath cell's
simulated agents (router, PLC, robot, FARO ION tracker) and runs the circles with the
real-time loop in the robot agent's process, fed by the tracker's stream over Zenoh. The
cell is not calibrated (its nominal base is ±5 mm off the truth: the run needs
``--allow-nominal``), so the correction may grow to 10 mm; the stale stop is 1 s: on a
loaded two-core machine an agent process can miss its CPU for longer than RSI's 0.1 s,
which this test does not judge."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cell.report import read_report
from cell.store import Store

ROOT = Path(__file__).resolve().parents[2]
BATH = ROOT / "cell" / "data" / "bath_cell.toml"

SHORT_BALLBAR = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" name="short ballbar" length-unit="mm"
       angle-unit="deg">
  <sequence>
    <ballbar id="bb" radius="100" circles="1" speed="50" pause="0.5" realtime="path"
             stale-stop="1.0" max-correction="10">
      <position x="2500" y="0" z="-100"/>
    </ballbar>
  </sequence>
</tasks>
"""


@pytest.mark.slow
def test_a_short_ballbar_runs_under_the_real_time_loop_of_the_robot_agent(tmp_path: Path) -> None:
    tasks = tmp_path / "ballbar.xml"
    tasks.write_text(SHORT_BALLBAR, encoding="utf-8")
    command = ["execute", str(tasks), "--cell", str(BATH), "--yes", "--allow-nominal"]
    result = subprocess.run(
        [sys.executable, "-m", "cell", *command],
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    (report_file,) = (tmp_path / "runs").glob("*/report.json")
    report = read_report(report_file)
    (task,) = report.tasks
    assert task.status == "completed"
    loop = task.realtime
    assert loop is not None
    assert loop.cycles > 500  # the loop ran every 4 ms over the circles
    assert loop.stopped is None
    assert loop.error_p95_m < 2e-3  # bounded; its accuracy is `cell bench ballbar`'s to judge
    ballbar = task.truth_ballbar  # the simulated QC20-W, read from truth for the report
    assert ballbar is not None
    assert ballbar.samples > 100
    assert ballbar.rms_m < 2e-3
    with Store.open(tmp_path / "runs") as store:
        assert store.faults(report.run_id) == []
        assert store.latest_calibration("reversal_model") is not None  # from the loop's record
    from dashboard_rrd import read_rrd

    from cell.dashboard import series

    rrd = read_rrd(tmp_path / "runs" / report.run_id / "recording.rrd")
    assert f"{series.BALLBAR}/ccw" in rrd.paths
    assert f"{series.BALLBAR}/cw" in rrd.paths
    assert rrd.series(series.PATH_ERROR), "the live path error is in the recording"
