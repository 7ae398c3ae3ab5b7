"""A cell across hosts: router, tracker, robot and controller in their own network namespaces.

The router's namespace holds a bridge; each other namespace joins it by a veth pair with
an address on one private subnet, so every agent reaches the router only over the
network, as on a plant network, and with mutual TLS: the cell's keys come from `cell keys
init`, the router's certificate names its address, and the router enforces the cell's
access control (with the simulation's sim/** grants: the agents run sim drivers). The PLC
and module agents run in the router's namespace. Nothing is created in the test's own
namespace, no traffic leaves the namespaces made here, and every one of them is deleted
afterwards, also on failure.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.bench.netns import Network, namespaces, netns_available
from cell.bench.netns import namespaces as _namespaces  # noqa: F401 - the drivers' tests import it
from cell.bench.partition import run_partition
from cell.celldesc import load_cell
from cell.certificates import issue
from cell.launcher import agent_command, cell_devices, router_command, spawn, stop_processes
from cell.protocol.access import identities
from cell.safety.panel import request_reset

pytestmark = [pytest.mark.netns, pytest.mark.slow]

HERE = Path(__file__).resolve().parent


@pytest.fixture
def network() -> Iterator[Network]:
    missing = netns_available()
    if missing is not None:
        pytest.skip(missing)
    net = Network.make()
    try:
        net.create(["tracker", "robot", "controller"])
        yield net
    finally:
        net.delete()
        assert not set(net.hosts.values()) & namespaces(), "a namespace was left behind"


def _logs(folder: Path) -> str:
    return "\n".join(f"{p.name}:\n{p.read_text()[-1500:]}" for p in folder.glob("*.log"))


def test_a_compensated_move_across_network_namespaces_over_mutual_tls(
    network: Network, tmp_path: Path
) -> None:
    cell = load_cell()
    cell_file = tmp_path / "cell.json"
    cell_file.write_text(json.dumps(cell.model_dump(mode="json", by_alias=True)))
    keys = tmp_path / "keys"
    router_address = network.addresses["router"]
    issue(keys, cell.id, identities(cell_devices(cell)), router_hosts=[router_address])
    endpoint = f"tls/{router_address}:7447"
    where = {"tracker": "tracker", "robot": "robot"}  # the rest: the router's namespace
    panel = Path(tempfile.mkdtemp(prefix="cell-panel-")) / "plc.panel"
    processes: dict[str, subprocess.Popen[bytes]] = {}
    try:
        processes["router"] = spawn(
            network.run_in("router", router_command(endpoint, cell_file, keys)),
            tmp_path / "router.log",
        )
        for device in cell_devices(cell):
            role = where.get(device.kind, "router")
            log = tmp_path / f"{device.kind}-{device.id}.log"
            command = agent_command(device, endpoint, cell_file, keys=keys, panel=panel)
            processes[str(device)] = spawn(network.run_in(role, command), log)
        deadline = time.monotonic() + 120.0
        while not panel.exists():  # the PLC starts latched: its operator resets it
            assert time.monotonic() < deadline, _logs(tmp_path)
            time.sleep(0.2)
        request_reset(panel, "test operator")
        move = [sys.executable, str(HERE / "compensated_move.py"), "--connect", endpoint]
        controller = subprocess.run(
            network.run_in("controller", [*move, "--keys", str(keys)]),
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert controller.returncode == 0, controller.stderr[-3000:] + _logs(tmp_path)
        result = json.loads(controller.stdout.strip().splitlines()[-1])
        assert result["status"] == "converged", result
        assert result["eps_p_m"] <= 50e-6
        assert result["eps_r_rad"] <= 5e-4
        assert "mutual TLS" in (tmp_path / "router.log").read_text()
        # Across the network, neither plain TCP nor the dashboard's certificate moves it.
        abuse = subprocess.run(
            network.run_in(
                "controller",
                [
                    sys.executable,
                    str(HERE / "abuse.py"),
                    "--router",
                    router_address,
                    "--keys",
                    str(keys),
                ],
            ),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert abuse.returncode == 0, abuse.stdout + abuse.stderr[-3000:]
        verdicts = json.loads(abuse.stdout.strip().splitlines()[-1])
        assert verdicts == {
            "plain tcp refused": True,
            "plain tcp to the tls port fails": True,
            "dashboard cannot move the robot": True,
            "controller moves the robot": True,
        }, verdicts
    finally:
        stop_processes(processes)
    for name, process in processes.items():
        assert process.poll() is not None, f"{name} still runs"


def test_a_partition_mid_move_stops_the_robot_on_its_watchdog(
    network: Network, tmp_path: Path
) -> None:
    """The controller's host is cut off mid-move (its link goes down silently, as when a
    cable is pulled): the robot stops on its heartbeat watchdog, not at the end of a lease."""
    result = run_partition(network, tmp_path, speed_mps=0.1, cut_s=1.5)
    logs = (tmp_path / "mover.log").read_text()[-3000:] if result.error else ""
    assert result.error is None, (result.error, logs)
    assert result.travel_m is not None
    # at 0.1 m/s the robot went on until the controller's lease ran out, about 0.12 m; its
    # 150 ms watchdog and 50 ms ramp now leave about 0.02 m
    assert result.travel_m < 0.06, result
