"""cell.bus on loopback zenoh: each test has its own port, multicast scouting is off."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from cell import bus as cb
from cell import protocol as p
from cell.pose_model import PoseModel

R1 = p.DeviceId("robot", "r1")
T1 = p.DeviceId("tracker", "t1")
PLAIN = {"multicast_scouting": False, "lease_s": 1.0}
ROOT = Path(__file__).resolve().parents[1]


def _state(seq: int) -> p.RobotState:
    return p.RobotState(
        seq=seq,
        t_s=seq * 0.004,
        T_base_flange=PoseModel(position_m=(1.0, 0.0, 1.2)),
        joints_rad=(0.0,) * 6,
        moving=False,
        settled=True,
    )


def _move(speed_mps: float = 0.1) -> p.MoveRequest:
    return p.MoveRequest(T_base_flange=PoseModel(position_m=(1.0, 0.0, 1.0)), speed_mps=speed_mps)


@pytest.fixture
def pair() -> Iterator[tuple[cb.Bus, cb.Bus]]:
    """An agent (listening peer) and a controller (connecting peer)."""
    endpoint = cb.free_endpoint()
    with (
        cb.open_session(name="robot/r1", mode="peer", listen=[endpoint], **PLAIN) as agent,
        cb.open_session(name="controller", mode="peer", connect=[endpoint], **PLAIN) as ctl,
    ):
        yield agent, ctl


def _get(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


def _until(condition, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        time.sleep(0.01)


# -- config -----------------------------------------------------------------------------


def test_config_overrides_are_applied(tmp_path: Path) -> None:
    file = tmp_path / "agent.json5"
    file.write_text(
        '{ mode: "client", // a comment\n connect: { endpoints: ["tcp/10.0.0.5:7447"] } }'
    )
    config = cb.make_config(
        file,
        connect=["tcp/127.0.0.1:9"],
        lease_s=0.75,
        multicast_scouting=False,
        options={"transport/link/tx/keep_alive": 3},
    )
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    assert _get(config, "transport/link/tx/lease") == 750
    assert _get(config, "transport/link/tx/keep_alive") == 3
    assert _get(config, "scouting/multicast/enabled") is False


def test_tls_and_auth_files_go_where_zenoh_reads_them(tmp_path: Path) -> None:
    for name in ("ca.pem", "cert.pem", "key.pem", "users.txt"):
        (tmp_path / name).write_text("x")
    config = cb.make_config(
        tls=cb.Tls(tmp_path / "ca.pem", tmp_path / "cert.pem", tmp_path / "key.pem", mutual=True),
        auth=cb.Auth(user="controller", password="pw", dictionary_file=tmp_path / "users.txt"),
    )
    tls = _get(config, "transport/link/tls")
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert tls["connect_certificate"] == tls["listen_certificate"] == str(tmp_path / "cert.pem")
    assert tls["connect_private_key"] == tls["listen_private_key"] == str(tmp_path / "key.pem")
    assert tls["enable_mtls"] is True
    usrpwd = _get(config, "transport/auth/usrpwd")
    assert (usrpwd["user"], usrpwd["password"]) == ("controller", "pw")
    assert usrpwd["dictionary_file"] == str(tmp_path / "users.txt")
    with pytest.raises(cb.BusConfigError, match=r"TLS root CA .*nope.pem: no such file"):
        cb.make_config(tls=cb.Tls(tmp_path / "nope.pem"))


def test_config_errors_name_the_file_and_key(tmp_path: Path) -> None:
    with pytest.raises(cb.BusConfigError, match=r"missing.json5: no such file"):
        cb.make_config(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer", lisen: {} }')
    with pytest.raises(cb.BusConfigError, match=r"bad.json5: not a valid zenoh config.*lisen"):
        cb.make_config(bad)
    with pytest.raises(cb.BusConfigError, match="mode 'server' is not one of"):
        cb.make_config(mode="server")
    with pytest.raises(cb.BusConfigError, match="cannot set listen/endpoints"):
        cb.make_config(listen=[42])  # type: ignore[list-item]
    with pytest.raises(cb.BusConfigError, match="lease_s must be positive"):
        cb.make_config(lease_s=0)


def test_a_client_without_a_router_fails_with_a_clear_message() -> None:
    endpoint = cb.free_endpoint()
    options = {"connect/timeout_ms": 300}
    with pytest.raises(cb.BusConfigError, match=rf"controller: cannot open .*{endpoint}.*router"):
        cb.open_session(
            name="controller", mode="client", connect=[endpoint], options=options, **PLAIN
        )


# -- publish / subscribe ----------------------------------------------------------------


def test_typed_publish_subscribe_round_trip(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = agent.keys.state(R1)
    received = ctl.queue(key, p.RobotState)
    publisher = agent.publisher(key)
    _until(lambda: publisher.matched)
    sent = [_state(i) for i in range(5)]
    for state in sent:
        publisher.put(state)
    assert [received.get(2.0) for _ in sent] == sent
    assert received.get_nowait() is None


def test_latest_value_never_lags_a_slow_reader(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = agent.keys.state(R1)
    latest = ctl.latest(key, p.RobotState)
    assert latest.latest() is None
    assert latest.age_s() is None
    publisher = agent.publisher(key)
    _until(lambda: publisher.matched)
    published = [-1]
    stop = threading.Event()

    def publish_at_500_hz() -> None:
        seq = 0
        while not stop.is_set():
            publisher.put(_state(seq))
            published[0] = seq
            seq += 1
            time.sleep(0.002)

    worker = threading.Thread(target=publish_at_500_hz)
    worker.start()
    try:
        seen = []
        first = latest.wait_newer(None, 2.0)
        for _ in range(10):  # a reader at about 10 Hz, 50 times slower than the stream
            time.sleep(0.1)
            seen.append(latest.latest().seq)
        assert all(b > a + 10 for a, b in zip([first.seq, *seen], seen, strict=False)), seen
    finally:
        stop.set()
        worker.join()
    newest = published[0]
    _until(lambda: latest.latest().seq == newest)  # the newest, not a backlog
    assert latest.wait_newer(newest - 1, 1.0).seq == newest
    with pytest.raises(cb.DeadlineError, match=f"no sample newer than seq {newest} on {key}"):
        latest.wait_newer(newest, 0.2)
    publisher.put(_state(0))  # a restarted publisher counts from 0 again
    assert latest.wait_newer(newest, 2.0).seq == 0


def test_queue_loses_nothing_in_a_burst(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = agent.keys.event(R1)
    received = ctl.queue(key, p.DeviceEvent, capacity=100_000)
    publisher = agent.publisher(key, cb.EVENT)
    _until(lambda: publisher.matched)
    count = 20_000
    for i in range(count):
        publisher.put(p.DeviceEvent(t_s=float(i), text="burst"))
    texts = []
    while len(texts) < count:
        texts.append(received.get(5.0).t_s)
    assert texts == [float(i) for i in range(count)]


def test_queue_overflow_is_reported_not_silent(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    key = agent.keys.event(R1)
    received = ctl.queue(key, p.DeviceEvent, capacity=10)
    publisher = agent.publisher(key, cb.EVENT)
    _until(lambda: publisher.matched)
    for i in range(25):
        publisher.put(p.DeviceEvent(t_s=float(i), text="x"))
    _until(lambda: len(received) == 10 and received.dropped == 15)
    with pytest.raises(cb.QueueOverflowError, match=r"15 sample.* dropped"):
        received.get(1.0)
    assert [e.t_s for e in received.drain()] == [float(i) for i in range(10)]


def test_a_foreign_major_version_on_a_stream_is_dropped_and_named(
    pair: tuple[cb.Bus, cb.Bus],
) -> None:
    agent, ctl = pair
    key = agent.keys.state(R1)
    latest = ctl.latest(key, p.RobotState)
    publisher = agent.session.declare_publisher(key)
    _until(lambda: publisher.matching_status.matching)
    publisher.put(struct.pack("<2sBB", b"cj", 2, 0) + p.encode(_state(1))[4:])
    _until(lambda: latest.drops.total == 1 or latest.latest() is not None)
    assert latest.latest() is None
    assert latest.age_s() is None
    assert ctl.dropped()[key] == {"undecodable": 1}
    assert "robot/r1 speaks protocol 2.0, this controller speaks" in latest.drops.last
    publisher.put(p.encode(_state(2)))  # the reader lives on
    assert latest.wait_newer(None, 5.0).seq == 2
    publisher.undeclare()


# -- commands ---------------------------------------------------------------------------


def _serve_move(agent: cb.Bus, calls: list[str] | None = None, delay_s: float = 0.0) -> None:
    def move(request: p.MoveRequest, context: cb.CommandContext) -> p.MotionResult:
        if calls is not None:
            calls.append(context.verb)
        if request.speed_mps > 1.0:
            raise cb.CommandError(p.ErrorCode.UNREACHABLE, "no faster than 1 m/s in this cell")
        if request.speed_mps > 0.5:
            raise RuntimeError("servo amplifier not ready")
        time.sleep(delay_s)
        return p.MotionResult(
            T_base_flange=request.T_base_flange, joints_rad=(0.0,) * 6, duration_s=delay_s
        )

    agent.serve_command(R1, "move_l", move)


def test_query_returns_the_typed_reply(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    _serve_move(agent)
    result = ctl.call(R1, "move_l", _move(), 5.0)
    assert isinstance(result, p.MotionResult)
    assert result.T_base_flange == _move().T_base_flange


def test_a_refusal_carries_the_agents_reason(
    pair: tuple[cb.Bus, cb.Bus], caplog: pytest.LogCaptureFixture
) -> None:
    agent, ctl = pair
    _serve_move(agent)
    with pytest.raises(cb.CommandError) as info:
        ctl.call(R1, "move_l", _move(speed_mps=2.0), 5.0)
    assert (info.value.device, info.value.code) == ("robot/r1", "unreachable")
    assert str(info.value) == (
        "robot/r1 refused cmd/move_l: unreachable: no faster than 1 m/s in this cell"
    )
    with pytest.raises(
        cb.CommandError, match=r"internal: internal error in robot/r1 cmd/move_l"
    ) as e:
        ctl.call(R1, "move_l", _move(speed_mps=0.8), 5.0)
    # the exception's text stays on the agent's host, in its log, under the reference sent
    assert "servo amplifier" not in str(e.value)
    assert "RuntimeError" not in str(e.value)
    reference = str(e.value).split("(ref ", 1)[1].split(")", 1)[0]
    [record] = [r for r in caplog.records if f"(ref {reference})" in r.getMessage()]
    assert record.exc_info is not None
    assert "servo amplifier" in str(record.exc_info[1])


def test_no_queryable_is_a_deadline_error(pair: tuple[cb.Bus, cb.Bus]) -> None:
    _, ctl = pair
    start = time.monotonic()
    with pytest.raises(cb.DeadlineError, match=r"^no reply from robot/r1 cmd/move_l within 0.3 s"):
        ctl.call(R1, "move_l", _move(), 0.3)
    assert time.monotonic() - start >= 0.3


def test_a_queryable_that_never_answers_is_a_deadline_error(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    held: list[zenoh.Query] = []
    queryable = agent.session.declare_queryable(agent.keys.cmd(R1, "stop"), held.append)
    try:
        with pytest.raises(cb.DeadlineError, match=r"no reply from robot/r1 cmd/stop within 0.5 s"):
            ctl.call(R1, "stop", p.Empty(), 0.5)
        assert len(held) == 1  # sent once, not re-sent while it was pending
    finally:
        held.clear()
        queryable.undeclare()


def test_the_deadline_error_says_when_the_device_is_not_alive(
    pair: tuple[cb.Bus, cb.Bus],
) -> None:
    _, ctl = pair
    ctl.presence()
    with pytest.raises(cb.DeadlineError, match="robot/r1 holds no liveliness token"):
        ctl.call(R1, "stop", p.Empty(), 0.2)


def test_the_first_query_right_after_connecting_is_retried_until_routed() -> None:
    endpoint = cb.free_endpoint()
    with cb.open_session(name="robot/r1", mode="peer", listen=[endpoint], **PLAIN) as agent:
        _serve_move(agent)
        for _ in range(3):
            with cb.open_session(
                name="controller", mode="peer", connect=[endpoint], **PLAIN
            ) as ctl:
                assert isinstance(ctl.call(R1, "move_l", _move(), 5.0), p.MotionResult)


def test_a_long_command_does_not_hold_up_another_verb(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    release = threading.Event()
    stopped_while_moving = threading.Event()

    def move(request: p.MoveRequest, context: cb.CommandContext) -> p.MotionResult:
        release.wait(10.0)
        return p.MotionResult(
            T_base_flange=request.T_base_flange, joints_rad=(0.0,) * 6, duration_s=1.0
        )

    def stop(request: p.Empty, context: cb.CommandContext) -> p.Ack:
        stopped_while_moving.set()
        release.set()
        return p.Ack(detail="stopped")

    agent.serve_command(R1, "move_l", move)
    agent.serve_command(R1, "stop", stop)
    results: list[p.Message] = []
    mover = threading.Thread(target=lambda: results.append(ctl.call(R1, "move_l", _move(), 10.0)))
    mover.start()
    assert ctl.call(R1, "stop", p.Empty(), 5.0) == p.Ack(detail="stopped")
    mover.join(10.0)
    assert stopped_while_moving.is_set()
    assert isinstance(results[0], p.MotionResult)


def test_a_request_that_waited_past_its_deadline_is_not_executed(
    pair: tuple[cb.Bus, cb.Bus],
) -> None:
    agent, ctl = pair
    calls: list[str] = []
    _serve_move(agent, calls, delay_s=0.6)
    ctl.call(R1, "move_l", _move(), 5.0)  # routed
    calls.clear()
    first = threading.Thread(target=lambda: ctl.call(R1, "move_l", _move(), 5.0))
    first.start()
    _until(lambda: len(calls) == 1)
    with pytest.raises(cb.DeadlineError):
        ctl.call(R1, "move_l", _move(), 0.2)  # queued behind the first, gives up
    first.join(5.0)
    time.sleep(0.3)
    assert len(calls) == 1


def test_a_request_of_another_major_version_is_refused(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    _serve_move(agent)
    ctl.call(R1, "move_l", _move(), 5.0)
    payload = struct.pack("<2sBB", b"cj", 2, 0) + p.encode(_move())[4:]
    replies = list(ctl.session.get(agent.keys.cmd(R1, "move_l"), payload=payload, timeout=5.0))
    error = p.decode(replies[0].err.payload.to_bytes(), p.ErrorReply)
    assert (error.device, error.code) == ("robot/r1", "protocol")
    ours = "{}.{}".format(*p.PROTOCOL_VERSION)
    assert f"speaks protocol 2.0, this robot/r1 speaks {ours}" in error.reason


def test_a_reply_of_the_wrong_type_is_refused_by_the_agent(
    pair: tuple[cb.Bus, cb.Bus], caplog: pytest.LogCaptureFixture
) -> None:
    agent, ctl = pair
    agent.serve_command(R1, "move_l", lambda request, context: p.Ack())
    with pytest.raises(cb.CommandError) as refused:
        ctl.call(R1, "move_l", _move(), 5.0)
    assert refused.value.code == "internal"
    assert "handler returned Ack, not MotionResult" in caplog.text


def test_call_checks_the_request_type(pair: tuple[cb.Bus, cb.Bus]) -> None:
    _, ctl = pair
    with pytest.raises(TypeError, match="robot move_l takes a MoveRequest, got Empty"):
        ctl.call(R1, "move_l", p.Empty(), 1.0)
    with pytest.raises(KeyError, match="robot has no command 'jump'"):
        ctl.call(R1, "jump", p.Empty(), 1.0)


def test_measure_handler_sees_the_querier_deadline(pair: tuple[cb.Bus, cb.Bus]) -> None:
    agent, ctl = pair
    remaining: list[float | None] = []

    def measure(request: p.TrackerMeasure, context: cb.CommandContext) -> p.TrackerMeasurement:
        remaining.append(context.remaining_s())
        raise cb.CommandError(p.ErrorCode.NO_TARGET, "no reflector in the beam")

    agent.serve_command(T1, "measure", measure)
    with pytest.raises(cb.CommandError, match="tracker/t1 refused cmd/measure: no_target"):
        ctl.call(T1, "measure", p.TrackerMeasure(window_s=0.5), 3.0)
    assert remaining[-1] is not None
    assert 0.0 < remaining[-1] <= 3.0


# -- liveliness -------------------------------------------------------------------------


def test_liveliness_appear_and_vanish_in_process() -> None:
    endpoint = cb.free_endpoint()
    events: list[tuple[str, p.DeviceId]] = []
    with cb.open_session(name="controller", mode="peer", listen=[endpoint], **PLAIN) as ctl:
        watch = ctl.watch_alive(
            on_appear=lambda d: events.append(("appear", d)),
            on_vanish=lambda d: events.append(("vanish", d)),
        )
        with cb.open_session(name="robot/r1", mode="peer", connect=[endpoint], **PLAIN) as agent:
            agent.declare_alive(R1)
            watch.wait_for(R1, 5.0)
            ctl.wait_for(R1, 5.0)  # the bus's own watch
            assert watch.alive() == {R1}
            assert watch.is_alive(R1)
        watch.wait_gone(R1, 5.0)
        _until(lambda: len(events) == 2)
        assert events == [("appear", R1), ("vanish", R1)]
        with pytest.raises(cb.DeadlineError, match="tracker/t1 did not appear on the bus"):
            ctl.wait_for(T1, 0.1)


def _agent_process(endpoint: str, lease_s: float) -> subprocess.Popen[str]:
    code = textwrap.dedent(
        f"""
        import time
        from cell import bus, protocol
        with bus.open_session(name="robot/r1", mode="peer", connect=[{endpoint!r}],
                              multicast_scouting=False, lease_s={lease_s}) as b:
            b.declare_alive(protocol.DeviceId("robot", "r1"))
            print("ready", flush=True)
            time.sleep(60)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env
    )


@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_a_killed_or_frozen_agent_vanishes(how: str) -> None:
    endpoint = cb.free_endpoint()
    lease_s = 1.0
    vanished: list[float] = []
    with cb.open_session(name="controller", mode="peer", listen=[endpoint], **PLAIN) as ctl:
        watch = ctl.watch_alive(on_vanish=lambda d: vanished.append(time.monotonic()))
        child = _agent_process(endpoint, lease_s)
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "ready"
            watch.wait_for(R1, 10.0)
            stopped_at = time.monotonic()
            child.send_signal(getattr(signal, how))
            # a killed process closes its sockets at once; a frozen one is noticed
            # only when its own lease runs out
            watch.wait_gone(R1, lease_s + 5.0)
            _until(lambda: bool(vanished))
            assert vanished[0] > stopped_at
        finally:
            if how == "SIGSTOP":
                child.send_signal(signal.SIGCONT)
            child.kill()
            child.wait(10)


# -- topology and lifecycle -------------------------------------------------------------


def test_a_session_through_a_router() -> None:
    endpoint = cb.free_endpoint()
    with (
        cb.open_session(name="router", mode="router", listen=[endpoint], **PLAIN),
        cb.open_session(name="robot/r1", mode="client", connect=[endpoint], **PLAIN) as agent,
        cb.open_session(name="controller", mode="client", connect=[endpoint], **PLAIN) as ctl,
    ):
        agent.declare_alive(R1)
        _serve_move(agent)
        ctl.wait_for(R1, 5.0)
        assert isinstance(ctl.call(R1, "move_l", _move(), 5.0), p.MotionResult)
        states = ctl.queue(agent.keys.state(R1), p.RobotState)
        publisher = agent.publisher(agent.keys.state(R1))
        _until(lambda: publisher.matched)
        publisher.put(_state(3))
        assert states.get(5.0).seq == 3


def test_an_agent_process_exits_cleanly_with_everything_declared() -> None:
    endpoint = cb.free_endpoint()
    code = textwrap.dedent(
        f"""
        from cell import bus, protocol as p
        r1 = p.DeviceId("robot", "r1")
        with bus.open_session(name="robot/r1", mode="peer", listen=[{endpoint!r}],
                              multicast_scouting=False) as b:
            b.declare_alive(r1)
            b.latest(b.keys.state(r1), p.RobotState)
            b.queue(b.keys.estop(), p.EStop)
            b.watch_alive(on_vanish=print)
            b.serve_command(r1, "stop", lambda req, ctx: p.Ack())
            b.publisher(b.keys.state(r1)).put(p.EStop(active=False, source="x"))
        print("closed", flush=True)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=30
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "closed"


def test_use_after_close_is_an_error() -> None:
    with cb.open_session(name="controller", mode="peer", listen=[cb.free_endpoint()], **PLAIN) as b:
        latest = b.latest(b.keys.state(R1), p.RobotState)
    with pytest.raises(cb.BusClosedError, match="the bus is closed"):
        b.latest(b.keys.state(R1), p.RobotState)
    with pytest.raises(cb.BusClosedError, match=r"subscription on .* is closed"):
        latest.wait_newer(None, 0.1)


def test_deploy_configs_load_and_set_a_lease() -> None:
    from importlib import resources

    shipped = resources.files("cell.data").joinpath("deploy")
    names = sorted(entry.name for entry in shipped.iterdir() if entry.name.endswith(".json5"))
    assert names == [
        "controller.json5",
        "dashboard.json5",
        "module.json5",
        "plc.json5",
        "robot.json5",
        "router.json5",
        "tracker.json5",
    ]
    for name in names:
        config = zenoh.Config.from_file(str(shipped.joinpath(name)))
        assert _get(config, "scouting/multicast/enabled") is False, name
        if name == "router.json5":
            assert _get(config, "mode") == "router"
            assert _get(config, "listen/endpoints")
        else:
            assert _get(config, "mode") == "client", name
            assert _get(config, "connect/endpoints"), name
            assert _get(config, "transport/link/tx/lease") <= 2000, name
    overridden = cb.make_config(shipped.joinpath("robot.json5"), connect=["tcp/127.0.0.1:1"])
    assert _get(overridden, "connect/endpoints") == ["tcp/127.0.0.1:1"]
