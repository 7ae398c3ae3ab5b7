"""The controller side never reads simulation truth: only `cell.simtruth` (and the launcher,
and the dashboard, which labels it) may reference ``sim/`` keys; `cell.clients.sim` may send
the operator's sim commands and see whether the cell is simulated, nothing more."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "cell"

TRUTH = re.compile(
    r"\bsim_(body|bodies|state|states|all)\b|/sim/|\bBodyPose\b"
    r"|\bSim(Robot|Module|Tracker|Plc)Truth\b|\bSIM_STATE_MODELS\b"
)
SIM_COMMANDS = re.compile(r"\bsim_(cmd|alive|alive_all)\b|\bSIM_COMMANDS\b")

PROTOCOL = {  # where the sim keys and messages are defined and re-exported
    "cell/protocol/__init__.py",
    "cell/protocol/keys.py",
    "cell/protocol/sim.py",
    "cell/protocol/commands.py",
    "cell/protocol/access.py",  # who may write each key, sim keys included (the router's ACL)
}
MAY_READ_TRUTH = {
    "cell/simtruth.py",
    "cell/launcher.py",
    *PROTOCOL,
    "cell/bench/dashboard.py",  # publishes synthetic truth for the dashboard to draw
    "cell/bench/faults.py",  # times the robot's true travel after each fault, floods sim keys
}
MAY_COMMAND_THE_SIM = {"cell/clients/sim.py", *PROTOCOL}


def violations(path: str, text: str) -> list[str]:
    """The lines of ``text`` (file ``path``, relative to the repository) that break the rule."""
    if path.startswith(("cell/dashboard/", "cell/bench/fidelity/")):
        return []  # the fidelity experiments drive the simulation itself, in-process
    found = []
    for number, line in enumerate(text.splitlines(), start=1):
        if TRUTH.search(line) and path not in MAY_READ_TRUTH:
            found.append(f"{path}:{number}: reads simulation truth: {line.strip()}")
        if SIM_COMMANDS.search(line) and path not in MAY_COMMAND_THE_SIM | MAY_READ_TRUTH:
            found.append(f"{path}:{number}: uses a sim key: {line.strip()}")
    return found


def test_no_controller_module_reads_simulation_truth() -> None:
    found = []
    for file in sorted(CELL.rglob("*.py")):
        path = file.relative_to(ROOT).as_posix()
        found += violations(path, file.read_text(encoding="utf-8"))
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    ("path", "line"),
    [
        ("cell/controller/motion.py", "latest = bus.latest(bus.keys.sim_body('c2'), BodyPose)"),
        ("cell/controller/motion.py", "key = f'cell/{cell_id}/sim/body/c2'"),
        ("cell/clients/robot.py", "self.bus.query(self.bus.keys.sim_cmd('reset'), ...)"),
        ("cell/clients/sim.py", "truth = bus.latest(keys.sim_state(robot), SimRobotTruth)"),
    ],
)
def test_the_scan_catches_a_reader(path: str, line: str) -> None:
    assert violations(path, line)


def test_the_scan_allows_the_truth_monitor_and_the_operator() -> None:
    assert not violations("cell/simtruth.py", "bus.keys.sim_bodies()")
    assert not violations("cell/clients/sim.py", "self.bus.keys.sim_cmd(verb)")
    assert not violations("cell/dashboard/ingest.py", "f'{keys.root}/sim/body/*'")
