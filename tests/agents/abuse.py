"""From another host: plain TCP and the dashboard's certificate cannot move the robot.

Run in the controller's network namespace by test_netns; prints one JSON line of verdicts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

from cell import bus as cb
from cell import protocol as p
from cell.celldesc import load_cell
from cell.pose_model import PoseModel

R1 = p.DeviceId("robot", "r1")


def _verdicts(router: str, keys: Path) -> dict[str, bool]:
    cell = load_cell()
    tls, plain = f"tls/{router}:7447", f"tcp/{router}:7447"
    out: dict[str, bool] = {}
    try:
        cb.make_config(connect=[plain])
        out["plain tcp refused"] = False
    except cb.BusConfigError:
        out["plain tcp refused"] = True
    try:  # the same, past the product's own check: zenoh's config straight
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([plain]))
        config.insert_json5("connect/timeout_ms", "2000")
        zenoh.open(config).close()
        out["plain tcp to the tls port fails"] = False
    except zenoh.ZError:
        out["plain tcp to the tls port fails"] = True
    with cb.open_session(
        cb.deploy_config("dashboard"),
        cell_id=cell.id,
        name="dashboard/x",
        connect=[tls],
        keys=keys,
        identity="dashboard",
    ) as dashboard:
        dashboard.wait_for(R1, 20.0)  # it may watch
        state = dashboard.latest(dashboard.keys.state(R1), p.RobotState).wait_newer(None, 10.0)
        move = p.MoveRequest(T_base_flange=state.T_base_flange, speed_mps=0.05)
        try:
            dashboard.call(R1, "move_l", move, 3.0)
            out["dashboard cannot move the robot"] = False
        except cb.DeadlineError:
            out["dashboard cannot move the robot"] = True
    with cb.open_session(
        cb.deploy_config("controller"),
        cell_id=cell.id,
        name="controller",
        connect=[tls],
        keys=keys,
        identity="controller",
    ) as controller:
        controller.wait_for(R1, 20.0)
        state = controller.latest(controller.keys.state(R1), p.RobotState).wait_newer(None, 10.0)
        here = PoseModel(
            position_m=state.T_base_flange.position_m, quat_wxyz=state.T_base_flange.quat_wxyz
        )
        from cell.clients import Robot

        robot = Robot(controller, R1)  # with the cell's lease: one owner moves the robot
        robot.setup(20.0)
        robot.take_lease(p.DeviceId("controller", "abuse"))
        try:
            result = robot.move_l(here.to_pose(), speed_mps=0.05, timeout_s=30.0)
        finally:
            robot.close()
        out["controller moves the robot"] = isinstance(result, p.MotionResult)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--router", required=True, help="the router's address")
    parser.add_argument("--keys", type=Path, required=True)
    args = parser.parse_args()
    print(json.dumps(_verdicts(args.router, args.keys)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
