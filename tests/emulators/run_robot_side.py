"""An emulated robot controller as a process: ``python run_robot_side.py --protocol rsi ...``.

It runs the KR C4 (RSI) or ABB (EGM) emulator against a driver at ``--driver ip:port`` for
``--seconds`` in real time, moving a simulated robot, and prints one JSON line: cycles,
answered, late, the emulator's events, why it stopped (if it did), how far the plant moved.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

from tests.emulators.plant import SimRobotPlant


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--protocol", choices=("rsi", "egm"), required=True)
    parser.add_argument("--files", type=Path, required=True, help="the robot-side files")
    parser.add_argument("--driver", required=True, help="ip:port of the driver")
    parser.add_argument("--bind", default="0.0.0.0")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--priority", type=int, default=0, help="SCHED_FIFO, as a robot's")
    args = parser.parse_args()
    host, port = args.driver.rsplit(":", 1)
    plant = SimRobotPlant()
    start = plant.state()[0].copy()
    if args.protocol == "rsi":
        from tests.emulators.kuka_rsi import ControllerConfig, KukaRsiController

        config = ControllerConfig.read(
            args.files / "cell_rsi_ethernet.xml",
            args.files / "cell_rsi.rsi.xml",
            args.files / "cell_rsi.src",
        )
        robot = KukaRsiController(config, plant, (host, int(port)), bind=(args.bind, 0))
    else:
        from tests.emulators.abb_egm import AbbEgmController, RapidGuards

        guards = RapidGuards.read(args.files / "CellEgm.mod")
        robot = AbbEgmController(guards, plant, (host, int(port)), bind=(args.bind, 0))
    robot.priority = args.priority
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    robot.start()
    done.wait(args.seconds)
    robot.stop()
    moved = plant.state()[0][:3, 3] - start[:3, 3]
    answers = robot.answer_times()
    print(
        json.dumps(
            {
                "cycles": len(robot.cycles),
                "answered": int(answers.size),
                "answer_p50_ms": float(np.median(answers) * 1e3) if answers.size else None,
                "late": robot.late,
                "events": robot.events[:20],
                "stopped": robot.stopped,
                "moved_m": moved.tolist(),
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
