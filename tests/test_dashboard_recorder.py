"""The recorder as the controller runs it: a ``cell dashboard`` child process behind a router."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from dashboard_rrd import read_rrd
from dashboard_sequence import CellScript, hexapod_run, publish
from typer.testing import CliRunner

from cell import protocol as p
from cell.bus import Bus, deploy_config, free_endpoint, make_config, open_session
from cell.cli import app
from cell.dashboard import RecorderError, Sinks, start_recorder

pytestmark = pytest.mark.slow


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    session = zenoh.open(make_config(mode="router", listen=[endpoint], multicast_scouting=False))
    try:
        yield endpoint
    finally:
        session.close()


@pytest.fixture
def controller(router: str) -> Iterator[Bus]:
    with open_session(
        mode="client", connect=[router], name="controller", multicast_scouting=False
    ) as bus:
        yield bus


def test_the_recorder_misses_nothing_between_ready_and_finish(
    router: str, controller: Bus, tmp_path: Path
) -> None:
    path = tmp_path / "runs" / "r-1" / "recording.rrd"
    script = CellScript(seed=5)
    run = hexapod_run(script)
    recorder = start_recorder([router], "lab", Sinks(save=path), run_id="r-1")
    recorder.wait_ready(30.0, bus=controller)
    publish(controller, script.steps, speed=50.0)  # as fast as a controller ever publishes
    assert recorder.finish(20.0) == 0
    assert not recorder.running
    rrd = read_rrd(path)
    assert rrd.recording_ids == ["r-1"]
    texts = rrd.texts("/log/tasks")
    assert texts[0].startswith(f"run {run['run_id']} (tasks/hexapod.xml) started")
    assert texts[-1] == f"run {run['run_id']} completed"
    iterations = run["docking"] + run["adjust"]
    assert [row[0] for row in rrd.series("/metrics/eps_p")] == [i.eps_p_m * 1e6 for i in iterations]
    assert any(line.startswith("cell dashboard: stopped after") for line in recorder.output)


def test_a_recorder_whose_controller_died_finishes_its_file(router: str, tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from cell.dashboard import Sinks, start_recorder\n"
        f"sinks = Sinks(save=Path({str(path)!r}))\n"
        f"r = start_recorder([{router!r}], 'lab', sinks, run_id='orphan')\n"
        "r.wait_ready(30.0)\n"
        "print(r.process.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert parent.stdout is not None
        child_pid = int(parent.stdout.readline())
        parent.send_signal(signal.SIGKILL)
        parent.wait(10.0)
        deadline = time.monotonic() + 20.0
        while _alive(child_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child_pid), "the recorder outlived its controller"
    finally:
        parent.kill()
    rrd = read_rrd(path)  # a complete file: it reads back
    assert rrd.recording_ids == ["orphan"]
    assert "/world/robot" in rrd.paths


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by init) counts as gone.
    with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
        return stat.read().split(") ")[1][0] != "Z"


def test_a_recorder_that_cannot_reach_the_bus_says_so(tmp_path: Path) -> None:
    unreachable = free_endpoint()
    # The shipped config, waiting 1 s for the router instead of 10: the outcome is the same.
    config = tmp_path / "dashboard.json5"
    config.write_text(
        deploy_config("dashboard").read_text().replace("timeout_ms: 10000", "timeout_ms: 1000")
    )
    recorder = start_recorder(
        [unreachable], "lab", Sinks(save=tmp_path / "r.rrd"), bus_args=["--config", str(config)]
    )
    with pytest.raises(RecorderError, match=r"(?s)exited before it was ready.*cannot open a zenoh"):
        recorder.wait_ready(60.0)
    with pytest.raises(RecorderError, match="failed with exit code 1"):
        recorder.finish()


def test_start_recorder_needs_a_sink() -> None:
    with pytest.raises(ValueError, match="save, serve, spawn or url"):
        start_recorder(["tcp/127.0.0.1:1"], "lab", Sinks())


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--cell", "missing.toml"], "missing.toml: no such cell description file"),
        (["--tls-cert", "c.pem"], "--tls-cert and --tls-key need --tls-ca"),
        (["--user", "ops"], "give both --user and --password-file"),
        (["--rate", "0"], "Invalid value for '--rate'"),
        (["--spawn"], "--spawn needs a display"),
        (["--save", "no/such/folder/r.rrd"], "no/such/folder is not a folder"),
    ],
)
def test_cell_dashboard_refuses_bad_options(
    args: list[str], message: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(app, ["dashboard", *args], prog_name="cell")
    assert result.exit_code == 2
    assert message in result.output


def test_the_dashboard_token_is_its_own_kind(router: str, controller: Bus, tmp_path: Path) -> None:
    recorder = start_recorder([router], "lab", Sinks(save=tmp_path / "r.rrd"), run_id="token")
    recorder.wait_ready(30.0, bus=controller)
    assert p.DeviceId("dashboard", recorder.name) in controller.presence().alive()
    assert recorder.token_key == "cell/lab/alive/dashboard/recorder-token"
    recorder.finish()
    controller.presence().wait_gone(p.DeviceId("dashboard", recorder.name), 10.0)


def test_cell_bench_dashboard_refuses_an_unknown_section() -> None:
    result = CliRunner().invoke(app, ["bench", "dashboard", "--section", "gpu"], prog_name="cell")
    assert result.exit_code == 2
    assert "unknown section gpu: choose from ingest, cpu" in result.output
