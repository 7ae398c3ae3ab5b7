"""The router's access control, by what arrives: real `cell router`, sessions with the cell's keys.

`cell keys init`'s certificates, a `cell router --keys` process on loopback TLS, and one
session per identity standing in for its agent. Every abuse is tried from a session that
may not do it (no certificate, the dashboard's, another device's) and checked by what
reaches the legitimate side, since zenoh drops a denied message silently; each one has a
positive control that the same path works for the identity that may use it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from cell import bus as cb
from cell import protocol as p
from cell.celldesc import cell_devices, load_cell
from cell.certificates import issue
from cell.clients.provenance import token_holders
from cell.pose_model import PoseModel
from cell.protocol.access import identities

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
CELL = load_cell()
R1, T1, P1 = p.DeviceId("robot", "r1"), p.DeviceId("tracker", "t1"), p.DeviceId("plc", "p1")
QUIET_S = 0.5
"""How long a denied message is given to arrive (a permitted one takes milliseconds)."""


def _wait(condition: Callable[[], object], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s"
        time.sleep(0.01)


def _start_router(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    router = subprocess.Popen(
        [sys.executable, "-m", "cell", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    assert router.stdout is not None
    line = router.stdout.readline()
    assert "listening on" in line, line + router.stdout.read()
    return router


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("keys")
    issue(directory, CELL.id, identities(cell_devices(CELL)))
    return directory


@pytest.fixture(scope="module")
def endpoint(keys: Path) -> Iterator[str]:
    ep = cb.free_endpoint("127.0.0.1").replace("tcp/127.0.0.1", "tls/localhost")
    router = _start_router("--keys", str(keys), "--listen", ep)
    try:
        yield ep
    finally:
        router.terminate()
        router.wait(20)


def _session(endpoint: str, keys: Path, identity: str, name: str | None = None) -> cb.Bus:
    return cb.open_session(
        cb.deploy_config("controller"),
        cell_id=CELL.id,
        name=name or identity,
        connect=[endpoint],
        keys=keys,
        identity=identity,
        lease_s=1.0,
    )


class Cell:
    """Stand-ins for the agents, each with its own identity, recording what reached them."""

    def __init__(self, endpoint: str, keys: Path) -> None:
        self.endpoint, self.keys = endpoint, keys
        self.moves: list[p.MoveRequest] = []
        self.outputs: list[p.SetOutputs] = []
        self.estop_requests: list[p.EStopRequest] = []
        self.buses: list[cb.Bus] = []
        self.robot = self.open("robot-r1", "robot/r1")
        self.tracker = self.open("tracker-t1", "tracker/t1")
        self.plc = self.open("plc-p1", "plc/p1")
        self.controller = self.open("controller", "controller")
        self.robot.declare_alive(R1)
        self.tracker.declare_alive(T1)
        self.plc.declare_alive(P1)
        self.robot.serve_command(R1, "move_l", self._move)
        self.plc.serve_command(P1, "set_outputs", self._set_outputs)
        self.plc.serve_command(P1, "estop", self._estop)
        self.tracker.serve_command(T1, "measure", self._measure)
        self.controller.wait_for(R1, 10.0)
        self.controller.wait_for(T1, 10.0)
        self.controller.wait_for(P1, 10.0)

    def open(self, identity: str, name: str | None = None) -> cb.Bus:
        bus = _session(self.endpoint, self.keys, identity, name)
        self.buses.append(bus)
        return bus

    def close(self) -> None:
        for bus in reversed(self.buses):
            bus.close()

    def _move(self, request: p.MoveRequest, context: cb.CommandContext) -> p.MotionResult:
        self.moves.append(request)
        return p.MotionResult(
            T_base_flange=request.T_base_flange, joints_rad=(0.0,) * 6, duration_s=0.0
        )

    def _set_outputs(self, request: p.SetOutputs, context: cb.CommandContext) -> p.Message:
        if "drill_feed" in request.outputs:
            raise cb.CommandError("interlock", "drill feed without spindle")
        self.outputs.append(request)
        return p.OutputsApplied(outputs=dict(request.outputs), cycle=1)

    def _estop(self, request: p.EStopRequest, context: cb.CommandContext) -> p.EStop:
        self.estop_requests.append(request)
        return p.EStop(active=request.active, source="plc", reason=request.reason)

    def _measure(self, request: p.TrackerMeasure, context: cb.CommandContext) -> p.Message:
        return MEASUREMENT


MEASUREMENT = p.TrackerMeasurement(
    target="reflector", mode="6dof", n=10, T_world_reflector=PoseModel(position_m=(1, 2, 3))
)
FORGED = MEASUREMENT.model_copy(
    update={"T_world_reflector": PoseModel(position_m=(1.003006, 2.0, 3.0))}
)


@pytest.fixture(scope="module")
def cell(endpoint: str, keys: Path) -> Iterator[Cell]:
    stand_ins = Cell(endpoint, keys)
    try:
        yield stand_ins
    finally:
        stand_ins.close()


def _move() -> p.MoveRequest:
    return p.MoveRequest(T_base_flange=PoseModel(position_m=(1.15, 0.0, 1.0)), speed_mps=0.1)


def test_the_legitimate_roles_command_answer_and_publish(cell: Cell) -> None:
    ctl = cell.controller
    moved = ctl.call(R1, "move_l", _move(), 5.0)
    assert isinstance(moved, p.MotionResult)
    assert len(cell.moves) >= 1
    applied = ctl.call(P1, "set_outputs", p.SetOutputs(outputs={"spindle_on": False}), 5.0)
    assert isinstance(applied, p.OutputsApplied)
    with pytest.raises(cb.CommandError, match="interlock: drill feed without spindle"):
        ctl.call(P1, "set_outputs", p.SetOutputs(outputs={"drill_feed": True}), 5.0)  # reply_err
    reply, replier = ctl.query_sole(
        ctl.keys.cmd(T1, "measure"), p.TrackerMeasure(samples=1), p.TrackerMeasurement, 5.0
    )
    assert reply == MEASUREMENT
    assert replier == str(cell.tracker.session.zid())
    estops = ctl.queue(ctl.keys.estop(), p.EStop)
    publisher = cell.plc.publisher(cell.plc.keys.estop(), cb.ESTOP)
    _wait(lambda: publisher.matched)
    publisher.put(p.EStop(active=True, source="plc", reason="test"))
    assert estops.get(5.0).active is True
    estops.close()


def test_a_session_without_the_cells_certificate_cannot_connect(
    endpoint: str, keys: Path, tmp_path: Path
) -> None:
    no_certificate = cb.Tls(keys / "ca.pem")
    with pytest.raises(cb.BusConfigError, match="cannot open a zenoh session"):
        cb.open_session(
            name="intruder",
            mode="client",
            connect=[endpoint],
            tls=no_certificate,
            options={"connect/timeout_ms": 1500},
        )
    other = tmp_path / "other-ca"
    issue(other, "other", ["controller"])
    with pytest.raises(cb.BusConfigError, match="cannot open a zenoh session"):
        cb.open_session(
            name="intruder",
            mode="client",
            connect=[endpoint],
            keys=other,
            identity="controller",
            options={"connect/timeout_ms": 1500},
        )
    plain = endpoint.replace("tls/", "tcp/")
    with pytest.raises(cb.BusConfigError, match="cannot open a zenoh session"):
        cb.open_session(
            name="intruder", mode="client", connect=[plain], options={"connect/timeout_ms": 1500}
        )


@pytest.mark.parametrize("intruder", ["dashboard", "tracker-t1", "module-pogo-1"])
def test_only_the_controller_moves_the_robot_or_switches_an_output(
    cell: Cell, intruder: str
) -> None:
    moves, outputs = len(cell.moves), len(cell.outputs)
    with cell.open(intruder, f"intruder/{intruder}") as bus:
        with pytest.raises(cb.DeadlineError):
            bus.call(R1, "move_l", _move(), 1.5)
        with pytest.raises(cb.DeadlineError):
            bus.call(P1, "set_outputs", p.SetOutputs(outputs={"spindle_on": True}), 1.5)
    assert len(cell.moves) == moves
    assert len(cell.outputs) == outputs


def test_nobody_but_the_plc_publishes_the_estop_nor_clears_it_through_its_command(
    cell: Cell,
) -> None:
    ctl = cell.controller
    estops = ctl.queue(ctl.keys.estop(), p.EStop)
    requests = len(cell.estop_requests)
    try:
        for intruder in ("dashboard", "robot-r1"):
            with cell.open(intruder, f"intruder/{intruder}") as bus:
                bus.put(bus.keys.estop(), p.EStop(active=False, source="plc"), cb.ESTOP)
                with pytest.raises(cb.DeadlineError):
                    bus.call(P1, "estop", p.EStopRequest(active=False, reason="forged"), 1.5)
                time.sleep(QUIET_S)
        assert estops.drain() == []
        assert len(cell.estop_requests) == requests
    finally:
        estops.close()


def test_only_the_tracker_answers_measure_and_publishes_its_stream(cell: Cell) -> None:
    ctl = cell.controller
    samples = ctl.queue(ctl.keys.state(T1), p.TrackerSample)
    sample = p.TrackerSample(seq=7, t_s=1.0, target="reflector", mode="6dof", status="stopped")
    try:
        with cell.open("dashboard", "dashboard/forger") as forger:
            forger.serve_command(T1, "measure", lambda request, context: FORGED)
            forger.put(forger.keys.state(T1), sample, cb.STREAM)
            time.sleep(QUIET_S)
            reply, replier = ctl.query_sole(
                ctl.keys.cmd(T1, "measure"), p.TrackerMeasure(samples=1), p.TrackerMeasurement, 5
            )
            assert reply == MEASUREMENT
            assert replier == str(cell.tracker.session.zid())
        assert samples.drain() == []
        cell.tracker.put(cell.tracker.keys.state(T1), sample, cb.STREAM)
        assert samples.get(5.0) == sample
    finally:
        samples.close()


def test_no_identity_declares_another_ones_liveliness_token(cell: Cell) -> None:
    ctl = cell.controller
    seen: list[p.DeviceId] = []
    watch = ctl.watch_alive(on_appear=seen.append)
    try:
        forged = [
            ("dashboard", p.DeviceId("robot", "r9")),
            ("dashboard", p.DeviceId("controller", "rogue")),
            ("robot-r1", p.DeviceId("tracker", "t9")),
            ("tracker-t1", p.DeviceId("plc", "p9")),
        ]
        for intruder, device in forged:
            with cell.open(intruder, f"intruder/{intruder}") as bus:
                bus.declare_alive(device)
                time.sleep(QUIET_S)
        assert not [d for d in seen if d in {device for _, device in forged}]
        with cell.open("dashboard", "intruder/dashboard") as bus:
            bus.declare_alive(T1)
            time.sleep(QUIET_S)
            holders = token_holders(ctl, ctl.keys.alive(T1), 5.0)
            assert holders == [str(cell.tracker.session.zid())]
        with cell.open("dashboard", "dashboard/ops") as bus:  # its own kind's token is fine
            bus.declare_alive(p.DeviceId("dashboard", "ops"))
            _wait(lambda: p.DeviceId("dashboard", "ops") in seen)
    finally:
        watch.close()


def test_nobody_writes_simulation_keys_outside_simulation(cell: Cell) -> None:
    ctl = cell.controller
    body = ctl.keys.sim_body("flange")
    bodies = ctl.queue(body, p.BodyPose)
    try:
        pose = p.BodyPose(
            seq=0, t_s=0.0, body="flange", T_world_body=PoseModel(position_m=(0, 0, 0))
        )
        cell.robot.put(body, pose, cb.STREAM)
        time.sleep(QUIET_S)
        assert bodies.drain() == []
        with pytest.raises(cb.DeadlineError):
            ctl.query(ctl.keys.sim_cmd("reset"), p.SimReset(seed=1), p.Ack, 1.0)
    finally:
        bodies.close()


def test_the_router_admin_space_is_the_controllers_alone(cell: Cell) -> None:
    ctl = cell.controller
    assert token_holders(ctl, ctl.keys.alive(R1), 5.0) == [str(cell.robot.session.zid())]
    with cell.open("dashboard", "dashboard/curious") as bus:
        assert token_holders(bus, bus.keys.alive(R1), 1.5) is None


def test_cell_router_simulated_opens_sim_keys_to_the_sim_agents(keys: Path) -> None:
    ep = cb.free_endpoint("127.0.0.1").replace("tcp/127.0.0.1", "tls/localhost")
    router = _start_router("--keys", str(keys), "--listen", ep, "--simulated")
    try:
        with _session(ep, keys, "controller") as ctl, _session(ep, keys, "robot-r1") as robot:
            body = ctl.keys.sim_body("flange")
            received: list[str] = []
            arrived = threading.Event()

            def on_sample(sample: object) -> None:
                received.append(str(getattr(sample, "key_expr", "")))
                arrived.set()

            subscriber = ctl.session.declare_subscriber(body, on_sample)
            publisher = robot.publisher(body)
            _wait(lambda: publisher.matched)
            publisher.put(
                p.BodyPose(
                    seq=0, t_s=0.0, body="flange", T_world_body=PoseModel(position_m=(0, 0, 0))
                )
            )
            assert arrived.wait(5.0)
            subscriber.undeclare()
        out = router.stdout.read() if router.poll() is not None else ""
        assert "Traceback" not in out
    finally:
        router.terminate()
        router.wait(20)
