"""A valid request of every command, for the tools that flood and fuzz the bus.

`cell bench faults` floods each command with one, and the abuse tests mutate one into
garbage; a request whose model has defaults for every field needs no entry here. A new
command whose request has required fields needs one (tests/test_bench_faults.py checks).
"""

from __future__ import annotations

from typing import TypeVar

from cell.pose_model import PoseModel
from cell.protocol.messages import Empty, Message
from cell.protocol.plc import EStopRequest, SetOutputs
from cell.protocol.realtime import LineModel, MovePath, PathModel, RealtimeStart
from cell.protocol.robot import LeaseRelease, LeaseRequest, MoveRequest, SetTool, SoftServo
from cell.protocol.sim import MountReflector, MountTool, PlaceSmr, SimBeamBreak, SimReset
from cell.protocol.tracker import SelectTarget, TrackerMeasure

__all__ = ["REQUESTS", "example_request"]

M = TypeVar("M", bound=Message)

REQUESTS: dict[type[Message], Message] = {
    MoveRequest: MoveRequest.model_validate(
        {"T_base_flange": {"position_m": (1.0, 0.0, 1.0)}, "speed_mps": 0.1}
    ),
    SetTool: SetTool(name="tool0"),
    SoftServo: SoftServo(active=False),
    TrackerMeasure: TrackerMeasure(samples=3),
    SelectTarget: SelectTarget(target="reflector"),
    SetOutputs: SetOutputs(outputs={"spindle_on": False}),
    EStopRequest: EStopRequest(active=True, source="example"),
    LeaseRequest: LeaseRequest(holder="controller/example"),
    LeaseRelease: LeaseRelease(lease="x"),
    MountReflector: MountReflector(target="reflector", body="c2"),
    MountTool: MountTool(tool=None),
    PlaceSmr: PlaceSmr(body=None),
    SimBeamBreak: SimBeamBreak(duration_s=0.0),
    SimReset: SimReset(seed=7),
    Empty: Empty(),
    MovePath: MovePath(
        path=PathModel(
            segments=[LineModel(start_m=(1.0, 0.0, 1.0), end_m=(1.01, 0.0, 1.0))],
            quat_wxyz=[(1.0, 0.0, 0.0, 0.0)] * 2,
        ),
        T_flange_tcp=PoseModel(position_m=(0.0, 0.0, 0.1)),
        speed_mps=0.01,
    ),
    RealtimeStart: RealtimeStart(
        T_world_base=PoseModel(position_m=(0.0, 0.0, 0.0)),
        T_flange_target=PoseModel(position_m=(0.0, 0.0, 0.1)),
    ),
}


def example_request(model: type[M]) -> M:
    """A valid ``model``: the one listed above, or the model's own defaults."""
    example = REQUESTS.get(model)
    return example if isinstance(example, model) else model()
