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
import os
import random
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from cell.celldesc import load_cell
from cell.certificates import issue
from cell.launcher import agent_command, cell_devices, router_command, spawn, stop_processes
from cell.protocol.access import identities

pytestmark = [pytest.mark.netns, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
LETTERS = {"router": "r", "tracker": "t", "robot": "b", "controller": "c"}  # for short names


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


def _namespaces() -> set[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=30)
    return {line.split()[0] for line in listing.stdout.splitlines() if line.strip()}


@dataclass
class Network:
    """Namespaces joined by veth pairs to a bridge in the router's namespace."""

    tag: str
    subnet: str  # the first three octets
    hosts: dict[str, str] = field(default_factory=dict)  # role -> namespace
    addresses: dict[str, str] = field(default_factory=dict)  # role -> IPv4 address

    def namespace(self, role: str) -> str:
        return f"c{LETTERS[role]}{self.tag}"

    def create(self, roles: Sequence[str]) -> None:
        router = self.namespace("router")
        _ip("netns", "add", router)
        self.hosts["router"] = router
        bridge = f"br{self.tag}"
        _ip("-n", router, "link", "set", "lo", "up")
        _ip("-n", router, "link", "add", bridge, "type", "bridge")
        self.addresses["router"] = f"{self.subnet}.1"
        _ip("-n", router, "addr", "add", f"{self.subnet}.1/24", "dev", bridge)
        _ip("-n", router, "link", "set", bridge, "up")
        for number, role in enumerate(roles, start=2):
            host = self.namespace(role)
            _ip("netns", "add", host)
            self.hosts[role] = host
            near, far = f"v{LETTERS[role]}{self.tag}", f"e{LETTERS[role]}{self.tag}"
            _ip("link", "add", near, "netns", router, "type", "veth", "peer", "name", far,
                "netns", host)  # fmt: skip
            _ip("-n", router, "link", "set", near, "master", bridge)
            _ip("-n", router, "link", "set", near, "up")
            self.addresses[role] = f"{self.subnet}.{number}"
            _ip("-n", host, "addr", "add", f"{self.subnet}.{number}/24", "dev", far)
            _ip("-n", host, "link", "set", far, "up")
            _ip("-n", host, "link", "set", "lo", "up")

    def delete(self) -> None:
        for host in self.hosts.values():
            subprocess.run(["ip", "netns", "delete", host], capture_output=True, timeout=30)

    def run_in(self, role: str, command: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.hosts[role], *command]


@pytest.fixture
def network() -> Iterator[Network]:
    if sys.platform != "linux" or os.geteuid() != 0:
        pytest.skip("network namespaces need Linux and root (ip netns)")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    tag = f"{os.getpid() % 1000:03d}{random.randrange(16**3):03x}"
    net = Network(tag, f"10.{random.randrange(200, 250)}.{random.randrange(1, 250)}")
    try:
        net.create(["tracker", "robot", "controller"])
        yield net
    finally:
        net.delete()
        assert not set(net.hosts.values()) & _namespaces(), "a namespace was left behind"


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
    processes: dict[str, subprocess.Popen[bytes]] = {}
    try:
        processes["router"] = spawn(
            network.run_in("router", router_command(endpoint, cell_file, keys)),
            tmp_path / "router.log",
        )
        for device in cell_devices(cell):
            role = where.get(device.kind, "router")
            log = tmp_path / f"{device.kind}-{device.id}.log"
            command = agent_command(device, endpoint, cell_file, keys=keys)
            processes[str(device)] = spawn(network.run_in(role, command), log)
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
