"""docs/deploy.md, run as written: keys, copies and every host's commands, in namespaces.

The page's hosts A (10.0.0.5), B (10.0.0.6) and C (10.0.0.7) are three network namespaces
joined by a bridge (`test_netns.Network`), their addresses substituted for the page's.
Each host's ``/etc/cell/keys`` is a folder of its own (``$CELL_KEYS``), filled by the
page's ``scp -p`` lines as written, so a file the page forgets to copy fails the host
that needs it. Commands run in the order of the page; each long-running one is waited for
until it says it is up, as an operator would look at its terminal.

It takes about a minute and a half (the hexapod run on three hosts), too long for every
run of the suite: set ``CELL_TEST_DEPLOY_PAGE=1`` to run it (after changing the page, the
deploy files or the bus options). test_netns covers TLS across namespaces every time.
"""

from __future__ import annotations

import glob
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_netns import Network, network  # noqa: F401 - the fixture

from cell.launcher import spawn, stop_processes
from cell.report import read_report

pytestmark = [
    pytest.mark.netns,
    pytest.mark.slow,
    pytest.mark.skipif(
        not os.environ.get("CELL_TEST_DEPLOY_PAGE"),
        reason="runs docs/deploy.md as written, about 90 s: set CELL_TEST_DEPLOY_PAGE=1",
    ),
]

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "deploy.md"
HOSTS = {"A": ("10.0.0.5", "router"), "B": ("10.0.0.6", "robot"), "C": ("10.0.0.7", "controller")}
UP = {"router": "listening on", "agent": "cell agent", "dashboard": "cell dashboard: ready"}
"""The commands that run until stopped, and what each prints once it is up."""
UP_TIMEOUT_S = 90.0


def blocks(text: str) -> dict[str, list[str]]:
    """The page's shell blocks after a ``<!-- deploy: NAME -->`` marker, by name."""
    found = re.findall(r"<!-- deploy: ([\w ]+) -->\n```sh\n(.*?)```", text, flags=re.S)
    return {name: [line for line in body.splitlines() if line.strip()] for name, body in found}


def _addresses(line: str, net: Network) -> str:
    for address, role in HOSTS.values():
        line = line.replace(address, net.addresses[role])
    return line


def _cell(line: str) -> list[str]:
    words = shlex.split(line)
    assert words[0] == "cell", line
    words = [str(ROOT / w) if w.startswith("tasks/") else w for w in words]
    return [sys.executable, "-m", "cell", *words[1:]]


def _wait_for(log: Path, text: str, process: subprocess.Popen[bytes], what: str) -> None:
    deadline = time.monotonic() + UP_TIMEOUT_S
    while text not in (log.read_text(errors="replace") if log.exists() else ""):
        assert process.poll() is None, f"{what} exited:\n{log.read_text()[-3000:]}"
        assert time.monotonic() < deadline, f"{what} not up:\n{log.read_text()[-3000:]}"
        time.sleep(0.1)


def test_the_deploy_page_runs_as_written_on_three_hosts(
    network: Network,  # noqa: F811 - the fixture of test_netns
    tmp_path: Path,
) -> None:
    page = blocks(PAGE.read_text(encoding="utf-8"))
    assert set(page) == {"keys", "copy", "host A", "host B", "host C"}, sorted(page)
    workstation = tmp_path / "workstation"
    workstation.mkdir()
    for line in page["keys"]:
        made = subprocess.run(
            _cell(_addresses(line, network)), cwd=workstation, capture_output=True, text=True
        )
        assert made.returncode == 0, made.stdout + made.stderr
    etc = {host: tmp_path / f"host-{host}" / "etc-cell-keys" for host in HOSTS}
    by_address = {network.addresses[role]: host for host, (_, role) in HOSTS.items()}
    for line in page["copy"]:
        words = shlex.split(_addresses(line, network))
        if words[0] == "ssh":  # ssh root@ADDR install -d -m 0755 /etc/cell/keys
            host = by_address[words[1].partition("@")[2]]
            etc[host].mkdir(parents=True, mode=0o755)
            continue
        assert words[:2] == ["scp", "-p"], line
        *sources, target = words[2:]
        address, _, folder = target.partition("@")[2].partition(":")
        assert folder == "/etc/cell/keys/", line
        for source in sources:
            files = glob.glob(str(workstation / source))
            assert files, f"{source}: no such file to copy ({line})"
            for file in files:
                shutil.copy2(file, etc[by_address[address]])  # keeps the mode, as scp -p
    for host in HOSTS:
        for key in etc[host].glob("*.key"):
            assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
        assert not (etc[host] / "ca.key").exists(), "the CA's key went to a host"
    processes: dict[str, subprocess.Popen[bytes]] = {}
    runs = tmp_path / "runs-on-C"
    runs.mkdir()
    try:
        for host in ("A", "B", "C"):
            role = HOSTS[host][1]
            for number, line in enumerate(page[f"host {host}"]):
                command = _cell(_addresses(line, network))
                env = ["env", f"CELL_KEYS={etc[host]}"]
                name = "router" if command[3] == "router" else f"{host}{number}-{command[3]}"
                if command[3] not in UP:  # a one-shot command: it runs to its end
                    done = subprocess.run(
                        network.run_in(role, [*env, *command]),
                        cwd=runs,
                        capture_output=True,
                        text=True,
                        timeout=900,
                    )
                    logs = "\n".join(
                        f"{p.name}:\n{p.read_text(errors='replace')[-1500:]}"
                        for p in tmp_path.glob("*.log")
                    )
                    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:] + logs
                    continue
                log = tmp_path / f"{name}.log"
                processes[name] = spawn(network.run_in(role, [*env, *command]), log)
                _wait_for(log, UP[command[3]], processes[name], line)
        router_log = (tmp_path / "router.log").read_text()
        assert "mutual TLS; access control of cell 'lab'" in router_log
        for log in tmp_path.glob("B*-agent.log"):
            assert "(mutual TLS as " in log.read_text(), log.read_text()
        reports = list(runs.glob("runs/*/report.json"))
        assert len(reports) == 1, reports
        assert read_report(reports[0]).status == "completed"
        assert (reports[0].parent / "recording.rrd").stat().st_size > 0
        for name, process in processes.items():
            assert process.poll() is None, f"{name} exited"
    finally:
        stop_processes(processes)
