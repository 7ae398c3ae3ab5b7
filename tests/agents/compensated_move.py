"""A compensated move of the c2 point through the device clients (thesis ch. 4 on the bus).

The reflector sits on c2 (the default cell's start). P is c2 itself: L is the measured
reflector through the nominal adapter, R the reported flange through the nominal base and
mount; `cell.compensation.CompensationLoop` steps S = B·L⁻¹·R until ε_p ≤ 50 µm and
ε_r ≤ 0.0005 rad as measured. The nominal base is off by millimetres and tenths of a
degree in the simulated cell, so the first steps are large; the steps are allowed 50 mm.

Importable by the tests, and a script for a controller in its own network namespace:
``python compensated_move.py --connect tcp/10.0.0.1:7447`` prints the result as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cell.celldesc import CellDescription
from cell.clients import CellClients
from cell.compensation import CompensationLoop, LoopConfig, LoopStatus
from cell.geometry import Pose

LOOP = LoopConfig(
    max_step_position_m=0.05, max_step_rotation_rad=0.05, timeout_s=90.0, max_iterations=15
)
SPEED_MPS = 0.05
SETTLE_S = 0.2
WINDOW_S = 0.3


@dataclass(frozen=True)
class MoveResult:
    status: str
    iterations: int
    eps_p_m: float
    eps_r_rad: float
    reason: str
    reference: tuple[float, ...]  # B: position and scalar-first quaternion


def compensated_move(
    clients: CellClients,
    cell: CellDescription,
    offset_m: tuple[float, float, float] = (0.0, 0.03, 0.02),
    loop_config: LoopConfig = LOOP,
) -> MoveResult:
    """Move c2 by ``offset_m`` (world) from where it is measured, closed through the tracker."""
    assert cell.robot.base is not None
    assert cell.tracker.reflector_adapter is not None
    T_world_base = cell.robot.base.to_pose()
    T_flange_c2 = cell.robot.mounts["c2"].to_pose()
    T_reflector_c2 = cell.tracker.reflector_adapter.to_pose().inv()
    robot, tracker = clients.robot, clients.tracker

    def measured() -> Pose:
        window = tracker.measure(window_s=WINDOW_S, min_samples=10, timeout_s=WINDOW_S + 5.0)
        return window.pose() @ T_reflector_c2

    def command(T_world_c2: Pose) -> None:
        target = T_world_base.inv() @ T_world_c2 @ T_flange_c2.inv()
        robot.move_l(target, speed_mps=SPEED_MPS, timeout_s=60.0)

    tracker.wait_ok(15.0)
    reference = Pose.from_translation(offset_m) @ measured()
    loop = CompensationLoop(reference, loop_config)
    command(reference)  # the approach through the model: R ≈ B
    start = time.monotonic()
    while loop.status is LoopStatus.RUNNING:
        before = robot.state().seq
        time.sleep(SETTLE_S)
        L = measured()
        state = robot.wait_state_after(before, timeout_s=2.0)
        R = T_world_base @ state.T_base_flange.to_pose() @ T_flange_c2
        iteration = loop.update(L, R, time.monotonic() - start)
        if iteration.steer is not None:
            command(iteration.steer)
    last = loop.iterations[-1]
    return MoveResult(
        status=loop.status.value,
        iterations=len(loop.iterations),
        eps_p_m=last.position_error_m,
        eps_r_rad=last.rotation_error_rad,
        reason=last.reason,
        reference=(*reference.position.tolist(), *reference.quat.tolist()),
    )


def main() -> int:
    """Connect to a router, run one compensated move, print the result as JSON."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--keys", type=Path, help="the cell's keys, for a tls/ endpoint")
    parser.add_argument("--timeout", type=float, default=60.0)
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
        clients = CellClients.connect(bus, cell, timeout_s=args.timeout)
        try:
            result = compensated_move(clients, cell)
        finally:
            clients.close()
    print(json.dumps(asdict(result)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
