"""Measurement provenance on loopback without TLS: forged replies, tokens and streams refused.

The cell's agents run in this process, as in test_agents, behind a router built as `cell
router` builds it (plain TCP on loopback: no access control, admin space readable). A
forger is another session on the same router, as a second user's script would be. The
controller's `Tracker` proxy must accept the tracker's own measurements only.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from cell import bus as cb
from cell import protocol as p
from cell.celldesc import cell_devices, load_cell
from cell.clients import CellClients, DeviceStalled, ProvenanceError, Tracker
from cell.clients.tracker import STALE_S
from cell.deployment import router_config
from cell.pose_model import PoseModel
from devices.agent import Agent
from devices.process import build_agent

pytestmark = pytest.mark.slow

CELL = load_cell()
T1 = p.DeviceId("tracker", "t1")
OFF_M = 3.006e-3  # the steered point's true error in the forged run of issue 15


def _router(endpoint: str) -> zenoh.Session:
    return zenoh.open(router_config(CELL, cb.BusOptions(listen=(endpoint,))).config)


def _session(endpoint: str, name: str) -> cb.Bus:
    return cb.open_session(
        cb.deploy_config("controller"), cell_id=CELL.id, name=name, connect=[endpoint]
    )


def _shifted(measurement: p.TrackerMeasurement, dx_m: float) -> p.TrackerMeasurement:
    assert measurement.T_world_reflector is not None
    x, y, z = measurement.T_world_reflector.position_m
    pose = measurement.T_world_reflector.model_copy(update={"position_m": (x + dx_m, y, z)})
    return measurement.model_copy(update={"T_world_reflector": pose})


@pytest.fixture(scope="module")
def cell_agents() -> Iterator[str]:
    endpoint = cb.free_endpoint()
    router = _router(endpoint)
    buses: list[cb.Bus] = []
    agents: list[Agent] = []
    try:
        for device in cell_devices(CELL):
            bus = cb.open_session(
                cb.deploy_config(device.kind),
                cell_id=CELL.id,
                name=str(device),
                connect=[endpoint],
            )
            buses.append(bus)
            agent = build_agent(bus, device.kind, device.id, CELL, "sim")
            agent.start()
            agents.append(agent)
        yield endpoint
    finally:
        for agent in agents:
            agent.close()
        for bus in buses:
            bus.close()
        router.close()


@pytest.fixture(scope="module")
def clients(cell_agents: str) -> Iterator[CellClients]:
    with _session(cell_agents, "controller") as bus:
        clients = CellClients.connect(bus, CELL, timeout_s=30.0, stop_robot_on_fault=False)
        assert clients.sim is not None
        clients.sim.reset(1)
        clients.tracker.wait_ok(15.0)
        yield clients
        clients.close()


def test_the_trackers_own_measurement_is_accepted(clients: CellClients) -> None:
    measurement = clients.tracker.measure(samples=20)
    assert measurement.n > 0  # how many depends on the tracker's thread keeping its rate


def test_a_forged_reply_racing_the_tracker_is_refused(
    clients: CellClients, cell_agents: str
) -> None:
    """Issue 15: a forged reply to measure, 3 mm off, made a run end `completed`."""
    honest = clients.tracker.measure(samples=10)
    with _session(cell_agents, "forger") as forger:
        forged = _shifted(honest, OFF_M)
        forger.serve(
            forger.keys.cmd(T1, "measure"), p.TrackerMeasure, lambda request, context: forged
        )
        time.sleep(0.5)  # the forger's queryable is routed
        with pytest.raises(ProvenanceError, match="only the tracker's session may") as refused:
            clients.tracker.measure(samples=10)
        assert refused.value.code == "second_reply"
    assert clients.tracker.measure(samples=10).n > 0


def test_a_second_holder_of_the_trackers_token_stops_measurements(
    clients: CellClients, cell_agents: str
) -> None:
    with _session(cell_agents, "forger") as forger:
        forger.declare_alive(T1)
        time.sleep(0.5)
        with pytest.raises(ProvenanceError, match="2 sessions hold the liveliness token") as err:
            clients.tracker.measure(samples=5)
        assert err.value.code == "impostor"
    time.sleep(0.5)
    assert clients.tracker.measure(samples=5).n > 0


class FakeTracker:
    """A session standing in for the tracker: its token, a 100 Hz stream, maybe ``measure``.

    ``shift_m`` moves its answers off the mean of the samples it published.
    """

    def __init__(self, endpoint: str, *, serve: bool = True, shift_m: float = 0.0) -> None:
        self.bus = _session(endpoint, "tracker/t1")
        self.bus.declare_alive(T1)
        self.shift_m = shift_m
        self._samples: list[p.TrackerSample] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._publisher = self.bus.publisher(self.bus.keys.state(T1))
        self._rng = np.random.default_rng(7)
        if serve:
            self.bus.serve_command(T1, "measure", self._measure)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(0.01):
            position = np.array([1.0, 2.0, 3.0]) + self._rng.normal(0.0, 20e-6, 3)
            sample = p.TrackerSample(
                seq=seq,
                t_s=time.monotonic(),
                target="reflector",
                mode="6dof",
                status="ok",
                T_world_reflector=PoseModel(position_m=tuple(float(v) for v in position)),
            )
            seq += 1
            with self._lock:
                self._samples.append(sample)
            self._publisher.put(sample)

    def _measure(self, request: p.TrackerMeasure, context: cb.CommandContext) -> p.Message:
        start = time.monotonic()
        assert request.samples is not None
        while True:
            with self._lock:
                taken = [s for s in self._samples if s.t_s > start]
            if len(taken) >= request.samples:
                break
            time.sleep(0.005)
        measurement = p.TrackerMeasurement.from_samples(taken[: request.samples])
        return _shifted(measurement, self.shift_m) if self.shift_m else measurement

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.close()


@pytest.fixture
def endpoint() -> Iterator[str]:
    ep = cb.free_endpoint()
    router = _router(ep)
    try:
        yield ep
    finally:
        router.close()


def _tracker_proxy(bus: cb.Bus) -> Tracker:
    tracker = Tracker(bus, T1)
    tracker.setup(10.0)
    return tracker


def test_a_measurement_that_disagrees_with_the_trackers_stream_is_refused(endpoint: str) -> None:
    fake = FakeTracker(endpoint, shift_m=OFF_M)
    try:
        with _session(endpoint, "controller") as bus:
            tracker = _tracker_proxy(bus)
            with pytest.raises(ProvenanceError, match=r"3006\.0 µm") as refused:
                tracker.measure(samples=20)
            assert refused.value.code == "stream"
            fake.shift_m = 0.0
            assert tracker.measure(samples=20).n == 20  # the same path, honest
            tracker.close()
    finally:
        fake.close()


def test_a_reply_from_a_session_that_holds_no_token_is_refused(endpoint: str) -> None:
    """The tracker is there (token, stream) but silent; another session answers for it."""
    fake = FakeTracker(endpoint, serve=False)
    try:
        with _session(endpoint, "controller") as bus, _session(endpoint, "forger") as forger:
            forged = p.TrackerMeasurement(
                target="reflector",
                mode="6dof",
                n=10,
                T_world_reflector=PoseModel(position_m=(1.003006, 2.0, 3.0)),
            )
            forger.serve(
                forger.keys.cmd(T1, "measure"), p.TrackerMeasure, lambda request, context: forged
            )
            tracker = _tracker_proxy(bus)
            time.sleep(0.5)
            with pytest.raises(ProvenanceError, match="holds the liveliness token") as refused:
                tracker.measure(samples=10)
            assert refused.value.code == "impostor"
            assert str(forger.session.zid()) in str(refused.value)
            tracker.close()
    finally:
        fake.close()


def test_a_tracker_gone_behind_a_forged_token_is_noticed_by_its_stream(endpoint: str) -> None:
    """Issue 15: a forged token hid a killed tracker for 2.1 s; its stream tells sooner."""
    fake = FakeTracker(endpoint)
    try:
        with _session(endpoint, "controller") as bus, _session(endpoint, "forger") as forger:
            forger.declare_alive(T1)
            tracker = _tracker_proxy(bus)
            assert tracker.stale_after_s == STALE_S < 2.0
            fake.close()  # killed: its token vanishes, the forger's stays
            deadline = time.monotonic() + 10.0
            while tracker.stale_fault() is None:
                assert time.monotonic() < deadline, "the stream never went stale"
                time.sleep(0.02)
            assert tracker.present  # the forged token still says it is there
            assert isinstance(tracker.stale_fault(), DeviceStalled)
            tracker.close()
    finally:
        fake.close()
