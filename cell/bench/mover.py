"""A controller in a process of its own, for faults that hit the controller: kill, freeze, cut.

``python -m cell.bench.mover --connect tls/10.0.0.1:7447 --keys DIR`` connects through
`cell.clients` (with the controller's certificate from ``--keys`` on a tls/ endpoint)
(taking the cell's lease), prints ``ready`` and then answers lines on stdin:

- ``move DY SPEED``: a MoveL of the flange by DY metres along the base's y axis at SPEED m/s,
  in the background; prints ``moving`` once the robot reports it moves;
- ``travel T``: waits until the robot's state is fresh again and it stands still (after a
  partition the session reconnects by itself), then prints one JSON line: where the robot
  was at monotonic time T (from the states this process received; CLOCK_MONOTONIC is one
  clock for every process of the host, namespaces included), where it came to rest, and
  the distance between;
- ``quit``.

The bench (`cell.bench.faults`) and the partition test drive it; it is no tool for people.
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
import threading
import time
from pathlib import Path

from cell.bus import deploy_config, open_session
from cell.celldesc import load_cell
from cell.clients import CellClients
from cell.geometry import Pose
from cell.protocol import RobotState

__all__ = ["main"]


class _History:
    """Every robot state this process received: (device time, position)."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.p: list[tuple[float, float, float]] = []
        self.lock = threading.Lock()

    def add(self, state: RobotState) -> None:
        with self.lock:
            if not self.t or state.t_s > self.t[-1]:
                self.t.append(state.t_s)
                self.p.append(state.T_base_flange.position_m)

    def at(self, t: float) -> tuple[float, float, float] | None:
        with self.lock:
            index = bisect.bisect_right(self.t, t) - 1
            return self.p[index] if index >= 0 else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cell.bench.mover")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--keys", type=Path, help="the cell's keys, for a tls/ endpoint")
    args = parser.parse_args(argv)
    cell = load_cell()
    say = lambda text: print(text, flush=True)  # noqa: E731
    with open_session(
        deploy_config("controller"),
        cell_id=cell.id,
        name="mover",
        connect=[args.connect],
        keys=args.keys,
        identity="controller",
    ) as bus:
        clients = CellClients.connect(bus, cell, timeout_s=60.0)
        history = _History()
        states = bus.queue(bus.keys.state(clients.robot.device), RobotState, capacity=100_000)
        stop = threading.Event()

        def record() -> None:
            while not stop.is_set():
                for state in states.drain():
                    history.add(state)
                time.sleep(0.005)

        recorder = threading.Thread(target=record, daemon=True)
        recorder.start()
        say("ready")
        for line in sys.stdin:
            verb, *rest = line.split()
            if verb == "move":
                distance, speed = float(rest[0]), float(rest[1])
                start = clients.robot.state().T_base_flange.to_pose()
                target = Pose.from_translation([0.0, distance, 0.0]) @ start

                def move(target: Pose = target, speed: float = speed) -> None:
                    try:
                        clients.robot.move_l(target, speed_mps=speed, timeout_s=120.0)
                    except Exception as exc:  # the fault under test ends it
                        print(f"# move ended: {type(exc).__name__}: {exc}", file=sys.stderr)

                threading.Thread(target=move, daemon=True).start()
                while not clients.robot.state().moving:
                    time.sleep(0.005)
                say("moving")
            elif verb == "travel":
                say(json.dumps(_travel(clients, history, float(rest[0]))))
            elif verb == "quit":
                break
        stop.set()
        clients.close()
    return 0


def _travel(clients: CellClients, history: _History, t_fault: float) -> dict[str, object]:
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # the session reconnects by itself after a cut
        try:
            state = clients.robot.wait_state_after(time.monotonic(), timeout_s=2.0)
        except Exception as exc:
            print(f"# waiting for the robot: {exc}", file=sys.stderr, flush=True)
            time.sleep(0.2)
            continue
        if not state.moving:
            break
        time.sleep(0.05)
    else:
        return {"error": "the robot's state did not come back within 60 s"}
    at_fault = history.at(t_fault)
    rest = state.T_base_flange.position_m
    if at_fault is None:
        return {"error": "no state before the fault"}
    travel = sum((a - b) ** 2 for a, b in zip(rest, at_fault, strict=True)) ** 0.5
    return {"at_fault_m": at_fault, "rest_m": rest, "travel_m": travel}


if __name__ == "__main__":
    raise SystemExit(main())
