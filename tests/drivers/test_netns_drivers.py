"""The RSI and EGM drivers over UDP between network namespaces, as on a plant network.

The robot agent with its protocol driver runs in the robot's namespace; the emulated robot
controller in the router's (another host on the cell's subnet); a controller in its own
namespace commands a MoveL through the router. The robot-side UDP traffic crosses the
bridge like the robot's Ethernet to the cell PC. Harness: tests/agents/test_netns.py.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.celldesc import load_cell
from cell.certificates import issue
from cell.launcher import agent_command, cell_devices, router_command, spawn, stop_processes
from cell.protocol import DeviceId
from cell.protocol.access import identities
from cell.safety.panel import request_reset
from tests.agents.test_netns import Network, _namespaces
from tests.drivers import egm_setup, rsi_setup

pytestmark = [pytest.mark.netns, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
EMULATOR = HERE.parent / "emulators" / "run_robot_side.py"


@pytest.fixture
def network() -> Iterator[Network]:
    if sys.platform != "linux" or os.geteuid() != 0:
        pytest.skip("network namespaces need Linux and root (ip netns)")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    tag = f"{os.getpid() % 1000:03d}{random.randrange(16**3):03x}"
    net = Network(tag, f"10.{random.randrange(200, 250)}.{random.randrange(1, 250)}")
    try:
        net.create(["robot", "controller"])
        yield net
    finally:
        net.delete()
        assert not set(net.hosts.values()) & _namespaces(), "a namespace was left behind"


@pytest.mark.parametrize("protocol", ["rsi", "egm"])
def test_a_move_through_the_driver_across_namespaces(
    network: Network, tmp_path: Path, protocol: str
) -> None:
    cell = load_cell()
    cell_file = tmp_path / "cell.json"
    cell_file.write_text(json.dumps(cell.model_dump(mode="json", by_alias=True)))
    robot_ip = network.addresses["robot"]
    port = 49152 if protocol == "rsi" else 6510
    # a loaded test machine can stall the emulator's process: the driver is patient
    if protocol == "rsi":
        files = rsi_setup.kuka_files(tmp_path, ip=robot_ip, port=port, patient=True)
        config = files / "rsi.toml"
    else:
        files = egm_setup.abb_files(tmp_path, ip=robot_ip, port=port, patient=True)
        config = files / "egm.toml"
    keys = tmp_path / "keys"  # off loopback the bus is mutual TLS (docs/deploy.md)
    router_address = network.addresses["router"]
    issue(keys, cell.id, identities(cell_devices(cell)), router_hosts=[router_address])
    endpoint = f"tls/{router_address}:7447"
    processes: dict[str, subprocess.Popen[bytes]] = {}
    try:
        processes["router"] = spawn(
            network.run_in("router", router_command(endpoint, cell_file, keys)),
            tmp_path / "router.log",
        )
        # the robot moves only with the PLC's e-stop heartbeat, once the PLC's operator reset it
        panel = Path(tempfile.mkdtemp(prefix="cell-panel-")) / "plc.panel"
        plc = agent_command(DeviceId("plc", cell.plc.id), endpoint, cell_file, keys=keys,
                            panel=panel)  # fmt: skip
        processes["plc"] = spawn(network.run_in("router", plc), tmp_path / "plc.log")
        command = agent_command(DeviceId("robot", cell.robot.id), endpoint, cell_file, keys=keys)
        command += ["--driver", protocol, "--driver-config", str(config)]
        processes["robot"] = spawn(network.run_in("robot", command), tmp_path / "robot.log")
        # the robot's program is started once the driver listens, as on the teach pendant
        deadline = time.monotonic() + 60
        while "cell agent robot" not in (tmp_path / "robot.log").read_text():
            assert time.monotonic() < deadline, (tmp_path / "robot.log").read_text()
            assert processes["robot"].poll() is None, (tmp_path / "robot.log").read_text()
            time.sleep(0.1)
        while not panel.exists():
            assert time.monotonic() < deadline, (tmp_path / "plc.log").read_text()
            time.sleep(0.1)
        request_reset(panel, "test operator")
        emulator = subprocess.Popen(
            network.run_in(
                "router",
                [
                    sys.executable, str(EMULATOR), "--protocol", protocol, "--files", str(files),
                    "--driver", f"{robot_ip}:{port}", "--bind", network.addresses["router"],
                    "--seconds", "120", "--priority", "30",
                ],
            ),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        move = subprocess.run(
            network.run_in(
                "controller",
                [
                    sys.executable, str(HERE / "netns_move.py"), "--connect", endpoint,
                    "--keys", str(keys),
                ],
            ),
            capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        emulator.send_signal(signal.SIGTERM)
        out, err = emulator.communicate(timeout=30)
        logs = "\n".join(f"{p.name}:\n{p.read_text()[-1500:]}" for p in tmp_path.glob("*.log"))
        assert move.returncode == 0, move.stderr[-2000:] + logs + err[-2000:] + out[-2000:]
        moved = json.loads(move.stdout.strip().splitlines()[-1])
        assert moved["dz_m"] == pytest.approx(0.01, abs=1e-4)
        side = json.loads(out.strip().splitlines()[-1])
        assert side["stopped"] is None, side
        assert side["moved_m"][2] == pytest.approx(0.01, abs=1e-4)
        assert not [e for e in side["events"] if "IPOC" in e or "seqno" in e or "LIMIT" in e]
        assert side["answered"] > 0  # how many in time depends on the machine's load
    finally:
        stop_processes(processes)
