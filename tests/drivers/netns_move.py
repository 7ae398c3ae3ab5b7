"""A controller's MoveL through the bus: ``python netns_move.py --connect tls/... --keys DIR``.

Waits for the robot's state, moves the flange by ``--dz`` along base z, prints JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cell.bus import deploy_config, open_session
from cell.celldesc import load_cell
from cell.clients.robot import Robot
from cell.protocol import DeviceId


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--dz", type=float, default=0.01)
    parser.add_argument("--keys", type=Path, help="the cell's keys, for a tls/ endpoint")
    args = parser.parse_args()
    cell = load_cell()
    with open_session(
        deploy_config("controller"),
        cell_id=cell.id,
        name="controller",
        connect=[args.connect],
        keys=args.keys,
        identity="controller",
    ) as bus:
        robot = Robot(bus, DeviceId("robot", cell.robot.id))
        robot.setup(30.0)
        robot.take_lease(DeviceId("controller", "netns-move"))  # one owner moves the robot
        start = robot.state().T_base_flange.to_pose()
        target = start.matrix.copy()
        target[2, 3] += args.dz
        from cell.geometry import Pose

        done = robot.move_l(Pose.from_matrix(target), speed_mps=0.02, timeout_s=60.0)
        robot.close()
    end = done.T_base_flange.to_pose().matrix
    print(json.dumps({"dz_m": float(end[2, 3] - start.matrix[2, 3])}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
