"""``cell sim`` in the foreground, ``cell estop`` against it, and Ctrl-C with a hung agent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.bus import free_endpoint
from cell.cli import app

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
PANELS = Path(tempfile.mkdtemp(prefix="cell-panels-"))  # the PLC's panel, this module's own
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_RUNTIME_DIR": str(PANELS)}


def children_of(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def cell(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cell", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout_s,
    )


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_cell_sim_serves_cell_estop_and_stops_on_ctrl_c_even_with_a_hung_agent() -> None:
    endpoint = free_endpoint()
    sim = subprocess.Popen(
        [sys.executable, "-m", "cell", "sim", "--listen", endpoint, "--seed", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert sim.stdout is not None
        banner = sim.stdout.readline()
        assert "alive after" in banner, banner + sim.stderr.read() if sim.poll() else banner
        assert f"at {endpoint}" in banner
        children = children_of(sim.pid)
        assert len(children) == 6  # the router and five agents

        raised = cell("estop", "--connect", endpoint, "--reason", "test")
        assert raised.returncode == 0, raised.stderr
        assert "e-stop ACTIVE (by operator: test)" in raised.stdout
        cleared = cell("estop", "--clear", "--connect", endpoint)
        assert cleared.returncode == 2  # nobody on the bus clears it
        assert "reset only at the PLC" in cleared.stderr
        reset = cell("estop", "--reset")  # the local panel, on the PLC agent's host
        assert reset.returncode == 0, reset.stderr
        assert "cell estop: e-stop reset" in reset.stdout

        hung = children[-1]
        os.kill(hung, signal.SIGSTOP)  # an agent that will not answer SIGINT or SIGTERM
        sim.send_signal(signal.SIGINT)
        out, err = sim.communicate(timeout=60)
        assert sim.returncode == 0, err
        assert "cell sim: stopped" in out
        deadline = time.monotonic() + 10.0
        while any(alive(pid) for pid in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in children if alive(pid)], "orphans left behind"
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait(10)


def test_cell_estop_without_a_cell_says_what_is_wrong() -> None:
    args = ["estop", "--connect", free_endpoint(), "--timeout-s", "1"]
    result = CliRunner().invoke(app, args, prog_name="cell")
    assert result.exit_code == 1
    assert "cell estop:" in result.stderr
    assert "is the router running and reachable?" in result.stderr


def test_cell_agent_refuses_a_module_that_is_not_in_the_cell() -> None:
    args = ["agent", "module", "--id", "tripod-9", "--connect", free_endpoint()]
    result = CliRunner().invoke(app, args, prog_name="cell")
    assert result.exit_code == 2
    assert "no module 'tripod-9' in cell 'lab' (modules: hexapod-1, pogo-1)" in result.stderr


def test_cell_agent_names_the_kinds_it_knows() -> None:
    result = CliRunner().invoke(app, ["agent", "foo"], prog_name="cell")
    assert result.exit_code == 2
    assert "unknown agent kind 'foo': expected one of tracker, robot, plc, module" in result.output
