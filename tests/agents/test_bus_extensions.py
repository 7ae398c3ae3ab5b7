"""What the agents added to cell.bus and the message poses: cancelled queries, queries every
queryable answers, waiting for a sample by arrival time, fast pose conversions."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh
from scipy.spatial.transform import Rotation

from cell import bus as cb
from cell import protocol as p
from cell.pose_model import PoseModel
from devices.poses import matrix_of, pose_model

R1 = p.DeviceId("robot", "r1")
PLAIN = {"multicast_scouting": False, "lease_s": 1.0}


@pytest.fixture
def pair() -> Iterator[tuple[cb.Bus, cb.Bus]]:
    endpoint = cb.free_endpoint()
    with (
        cb.open_session(name="robot/r1", mode="peer", listen=[endpoint], **PLAIN) as agent,
        cb.open_session(name="controller", mode="peer", connect=[endpoint], **PLAIN) as ctl,
    ):
        yield agent, ctl


def test_a_cancelled_query_ends_at_once(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    release = threading.Event()

    def slow(request: p.Empty, context: cb.CommandContext) -> p.Ack:
        release.wait(10.0)
        return p.Ack()

    agent.serve_command(R1, "stop", slow)
    token = zenoh.CancellationToken()
    threading.Timer(0.3, token.cancel).start()
    started = time.monotonic()
    with pytest.raises(cb.QueryCancelledError, match="robot/r1"):
        ctl.call(R1, "stop", p.Empty(), 10.0, cancel=token)
    assert time.monotonic() - started < 5.0  # long before its 10 s deadline
    release.set()


def test_every_queryable_answers_a_query_to_all(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = ctl.keys.sim_cmd("reset")
    for name in ("robot/r1", "tracker/t1"):
        agent.serve(key, p.SimReset, lambda r, c, name=name: p.Ack(detail=name), p.Ack)

    def refuse(request: p.SimReset, context: cb.CommandContext) -> p.Ack:
        raise cb.CommandError(p.ErrorCode.INVALID, "not now")

    agent.serve(key, p.SimReset, refuse, p.Ack)
    answers = ctl.query_all(key, p.SimReset(seed=3), p.Ack, 5.0, expected=3)
    assert sorted(a.detail for a in answers if isinstance(a, p.Ack)) == ["robot/r1", "tracker/t1"]
    [refused] = [a for a in answers if isinstance(a, cb.CommandError)]
    assert refused.code == "invalid"


def test_wait_after_takes_only_what_arrived_later(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = ctl.keys.state(R1)
    latest = ctl.latest(key, p.ModuleState)
    publisher = agent.publisher(key)

    def state(seq: int) -> p.ModuleState:
        return p.ModuleState(seq=seq, t_s=0.0, id="m", kind="pogo", locked=True, docked=False)

    deadline = time.monotonic() + 10.0
    while latest.latest() is None:  # until the routes exist
        assert time.monotonic() < deadline
        publisher.put(state(0))
        time.sleep(0.05)
    now = time.monotonic()
    with pytest.raises(cb.DeadlineError, match="arriving after the wait began"):
        latest.wait_after(now, 0.2)
    threading.Timer(0.1, lambda: publisher.put(state(1))).start()
    assert latest.wait_after(now, 5.0).seq == 1
    assert latest.wait_after(now, 0.0).seq == 1  # already here: no waiting


def test_message_poses_round_trip_as_valid_messages() -> None:
    rng = np.random.default_rng(0)
    rotations = Rotation.random(200, random_state=rng)
    for rotation, position in zip(rotations, rng.normal(size=(200, 3)), strict=True):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rotation.as_matrix(), position
        model = pose_model(T)
        assert model == PoseModel.model_validate(model.model_dump())  # a valid message
        np.testing.assert_allclose(model.quat_wxyz, rotation.as_quat(True, scalar_first=True))
        np.testing.assert_allclose(matrix_of(model), T, atol=1e-12)
