"""A network partition mid-move: the controller's host is cut off from the cell.

The router and every agent run in one network namespace, the controller
(`cell.bench.mover`) in another, joined by a veth pair (`cell.bench.netns`), over mutual
TLS with keys made for the run (`cell.certificates`), as the bus requires off loopback. Mid-move the
controller's link goes down silently, as when a cable is pulled; after ``cut_s`` it comes
back, the controller's session reconnects by itself, and the controller says how far the
robot went after the cut. Before issue 15 the robot went on until the controller's
liveliness lease ran out (about 1.3 s, 0.12 m at 0.1 m/s); its heartbeat watchdog now stops
it within 150 ms.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from cell.bench.netns import Network
from cell.celldesc import cell_devices, load_cell
from cell.certificates import issue
from cell.launcher import agent_command, router_command, spawn, stop_processes
from cell.protocol.access import identities
from cell.safety.panel import request_reset

__all__ = ["PartitionResult", "run_partition"]


@dataclass(frozen=True)
class PartitionResult:
    travel_m: float | None
    error: str | None
    logs: Path


def run_partition(
    network: Network, logs: Path, *, speed_mps: float = 0.1, cut_s: float = 1.5
) -> PartitionResult:
    """Cut the controller off mid-move on ``network`` (made with roles ["controller"])."""
    cell = load_cell()
    logs.mkdir(parents=True, exist_ok=True)
    cell_file = logs / "cell.json"
    cell_file.write_text(json.dumps(cell.model_dump(mode="json", by_alias=True)))
    panels = Path(tempfile.mkdtemp(prefix="cell-panel-"))
    panel = panels / "plc.panel"
    keys = logs / "keys"
    router_address = network.addresses["router"]
    issue(keys, cell.id, identities(cell_devices(cell)), router_hosts=[router_address])
    endpoint = f"tls/{router_address}:7447"
    processes: dict[str, subprocess.Popen[bytes]] = {}
    mover: subprocess.Popen[str] | None = None
    try:
        processes["router"] = spawn(
            network.run_in("router", router_command(endpoint, cell_file, keys)),
            logs / "router.log",
        )
        for device in cell_devices(cell):
            command = agent_command(device, endpoint, cell_file, keys=keys, panel=panel)
            log = logs / f"{device.kind}-{device.id}.log"
            processes[str(device)] = spawn(network.run_in("router", command), log)
        deadline = time.monotonic() + 120.0
        while not panel.exists():
            if time.monotonic() > deadline:
                return PartitionResult(None, "the PLC agent did not start", logs)
            time.sleep(0.2)
        request_reset(panel, "the bench's operator")  # the PLC starts latched
        with open(logs / "mover.log", "w") as errors:
            mover = subprocess.Popen(
                network.run_in(
                    "controller",
                    [
                        sys.executable,
                        "-m",
                        "cell.bench.mover",
                        "--connect",
                        endpoint,
                        "--keys",
                        str(keys),
                    ],
                ),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=errors,
                text=True,
            )
        assert mover.stdin is not None
        assert mover.stdout is not None
        if mover.stdout.readline().strip() != "ready":
            return PartitionResult(None, "the controller did not connect", logs)
        mover.stdin.write(f"move 0.3 {speed_mps}\n")
        mover.stdin.flush()
        if mover.stdout.readline().strip() != "moving":
            return PartitionResult(None, "the robot did not move", logs)
        time.sleep(0.5)
        cut = time.monotonic()
        network.cut("controller")
        time.sleep(cut_s)
        network.heal("controller")
        mover.stdin.write(f"travel {cut}\n")
        mover.stdin.flush()
        result = json.loads(mover.stdout.readline() or '{"error": "no answer"}')
        mover.stdin.write("quit\n")
        mover.stdin.flush()
        mover.wait(30)
        if "error" in result:
            return PartitionResult(None, str(result["error"]), logs)
        return PartitionResult(float(result["travel_m"]), None, logs)
    finally:
        if mover is not None and mover.poll() is None:
            mover.kill()
            mover.wait(10)
        stop_processes(processes)
        shutil.rmtree(panels, ignore_errors=True)
