"""Bus benchmark: encodings, one-way latency, throughput and a sustained cell-rate stream.

Typed messages (`cell.protocol` through `cell.bus`) run beside raw
zenoh-python bytes of the same size, in the same run, interleaved, so both
see the same machine load; the tables give the ratio.

One-way latency uses one clock: the publisher is a separate process on the
same host and reads ``time.monotonic_ns()`` (CLOCK_MONOTONIC, shared by all
processes on Linux); the subscriber reads the same clock on arrival. Raw
bytes carry the stamp and are timed from ``put`` to zenoh's callback. Typed
messages are timed per seq from ``Publisher.put(message)`` to the decoded
message in the reader's thread (encoding, the hop, the hand-off from the
callback thread, decoding), and also from before the message was built.
"""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing as mp
import queue as queue_module
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from cell import bus as cb
from cell import protocol as p
from cell.pose_model import PoseModel

SECTIONS = ("encoding", "latency", "throughput", "sustained")
_Q = (0.5, 0.5, -0.5, 0.5)  # a unit quaternion with no zero component


def tracker_sample(seq: int, t_s: float) -> p.TrackerSample:
    pose = PoseModel(position_m=(2.1234567, -0.7654321, 1.0987654), quat_wxyz=_Q)
    return p.TrackerSample(
        seq=seq,
        t_s=t_s,
        target="refl-1",
        mode="6dof",
        status="ok",
        T_world_reflector=pose,
        sigma_position_m=1.2e-5,
        sigma_rotation_rad=3.4e-5,
    )


def robot_state(seq: int, t_s: float) -> p.RobotState:
    pose = PoseModel(position_m=(1.2345678, 0.3456789, 1.4567891), quat_wxyz=_Q)
    return p.RobotState(
        seq=seq,
        t_s=t_s,
        T_base_flange=pose,
        joints_rad=(0.1234, -0.2345, 0.3456, -0.4567, 0.5678, -0.6789),
        moving=True,
        settled=False,
        tool="chuck",
    )


MAKERS: dict[str, Callable[[int, float], p.StreamMessage]] = {
    "TrackerSample": tracker_sample,
    "RobotState": robot_state,
}
MODELS: dict[str, type[p.StreamMessage]] = {
    "TrackerSample": p.TrackerSample,
    "RobotState": p.RobotState,
}


# -- encodings --------------------------------------------------------------------------

# The struct codecs are baselines for the benchmark's own messages (ok 6DOF samples),
# not a product encoding: they drop what those messages do not use.
_STATUS = ("ok", "beam_broken", "out_of_angle", "out_of_range", "stopped")
# seq, t_s, mode, status, pose (7), σ position, σ rotation, len(target)
_TRACKER = struct.Struct("<qdBB7d2dB")
# seq, t_s, pose (7), joints (6), moving, settled, soft servo, len(tool), len(fault)
_ROBOT = struct.Struct("<qd7d6d3BBB")


def _pose_values(pose: PoseModel) -> tuple[float, ...]:
    return (*pose.position_m, *pose.quat_wxyz)


def _pose_construct(values: Sequence[float]) -> PoseModel:
    x, y, z, w, qx, qy, qz = values
    return PoseModel.model_construct(position_m=(x, y, z), quat_wxyz=(w, qx, qy, qz))


def struct_encode_tracker(s: p.TrackerSample) -> bytes:
    target = s.target.encode()
    pose = _pose_values(s.T_world_reflector) if s.T_world_reflector else (0.0,) * 7
    head = _TRACKER.pack(
        s.seq,
        s.t_s,
        s.mode == "6dof",
        _STATUS.index(s.status),
        *pose,
        s.sigma_position_m or 0.0,
        s.sigma_rotation_rad or 0.0,
        len(target),
    )
    return head + target


def struct_decode_tracker(data: bytes, validate: bool) -> p.TrackerSample:
    v = _TRACKER.unpack_from(data)
    fields = {
        "seq": v[0],
        "t_s": v[1],
        "mode": "6dof" if v[2] else "3dof",
        "status": _STATUS[v[3]],
        "target": data[_TRACKER.size : _TRACKER.size + v[13]].decode(),
        "sigma_position_m": v[11],
        "sigma_rotation_rad": v[12],
    }
    if validate:
        pose = {"position_m": v[4:7], "quat_wxyz": v[7:11]}
        return p.TrackerSample.model_validate({**fields, "T_world_reflector": pose})
    return p.TrackerSample.model_construct(**fields, T_world_reflector=_pose_construct(v[4:11]))


def struct_encode_robot(s: p.RobotState) -> bytes:
    tool, fault = s.tool.encode(), (s.fault or "").encode()
    head = _ROBOT.pack(
        s.seq,
        s.t_s,
        *_pose_values(s.T_base_flange),
        *s.joints_rad,
        s.moving,
        s.settled,
        s.soft_servo,
        len(tool),
        len(fault),
    )
    return head + tool + fault


def struct_decode_robot(data: bytes, validate: bool) -> p.RobotState:
    v = _ROBOT.unpack_from(data)
    tool_end = _ROBOT.size + v[18]
    fault = data[tool_end : tool_end + v[19]].decode() or None
    fields = {
        "seq": v[0],
        "t_s": v[1],
        "joints_rad": v[9:15],
        "moving": bool(v[15]),
        "settled": bool(v[16]),
        "soft_servo": bool(v[17]),
        "tool": data[_ROBOT.size : tool_end].decode(),
        "fault": fault,
    }
    if validate:
        pose = {"position_m": v[2:5], "quat_wxyz": v[5:9]}
        return p.RobotState.model_validate({**fields, "T_base_flange": pose})
    return p.RobotState.model_construct(**fields, T_base_flange=_pose_construct(v[2:9]))


STRUCT_CODECS: dict[str, tuple[Callable[[Any], bytes], Callable[[bytes, bool], Any]]] = {
    "TrackerSample": (struct_encode_tracker, struct_decode_tracker),
    "RobotState": (struct_encode_robot, struct_decode_robot),
}


def _per_call_us(function: Callable[[], object], calls: int, repeats: int = 5) -> float:
    """Best of ``repeats`` runs of ``calls`` calls in a tight loop, µs per call."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for _ in range(calls):
            function()
        best = min(best, (time.perf_counter_ns() - start) / calls / 1e3)
    return best


def _cold_call_us(function: Callable[[], object], calls: int = 200, gap_s: float = 0.002) -> float:
    """Median µs of single calls, each after ``gap_s`` idle (a message every 2 ms, 500 Hz)."""
    times = []
    for _ in range(calls):
        time.sleep(gap_s)
        start = time.perf_counter_ns()
        function()
        times.append(time.perf_counter_ns() - start)
    return float(np.median(times)) / 1e3


@dataclass(frozen=True)
class EncodingRow:
    message: str
    encoding: str
    size_bytes: int | None
    encode_us: float | None
    decode_us: float | None
    encode_cold_us: float | None
    decode_cold_us: float | None


def _msgpack() -> Any:
    """msgpack, a baseline of the encoding table, or None: it is the optional extra ``bench``."""
    try:
        import msgpack  # type: ignore[import-untyped, import-not-found, unused-ignore]
    except ImportError:
        return None
    return msgpack


def measure_encodings(calls: int = 5000) -> list[EncodingRow]:
    """Encode and decode time, hot and cold, and size of each candidate encoding, same run."""
    return [row for name in MAKERS for row in _encoding_rows(name, calls)]


def _encoding_rows(name: str, calls: int) -> list[EncodingRow]:
    make, model = MAKERS[name], MODELS[name]
    message = make(123456, 1234.5678)
    json_payload = p.encode(message)
    struct_encode, struct_decode = STRUCT_CODECS[name]
    packed_struct = struct_encode(message)
    assert p.decode(json_payload, model) == message
    assert struct_decode(packed_struct, True) == message
    cases: list[tuple[str, bytes, Callable[[], object], Callable[[], object]]] = [
        ("pydantic JSON (chosen)", json_payload, lambda: p.encode(message),
         lambda: p.decode(json_payload, model)),
        ("struct, validated", packed_struct, lambda: struct_encode(message),
         lambda: struct_decode(packed_struct, True)),
        ("struct, unvalidated", packed_struct, lambda: struct_encode(message),
         lambda: struct_decode(packed_struct, False)),
    ]  # fmt: skip
    msgpack = _msgpack()
    if msgpack is not None:
        packed = msgpack.packb(message.model_dump())
        assert model.model_validate(msgpack.unpackb(packed)) == message
        cases.insert(1, (
            "msgpack of model_dump", packed, lambda: msgpack.packb(message.model_dump()),
            lambda: model.model_validate(msgpack.unpackb(packed)),
        ))  # fmt: skip
    rows = [
        EncodingRow(
            name,
            label,
            len(payload),
            _per_call_us(enc, calls),
            _per_call_us(dec, calls),
            _cold_call_us(enc),
            _cold_call_us(dec),
        )
        for label, payload, enc, dec in cases
    ]
    build = lambda: make(1, 2.0)  # noqa: E731
    rows.append(
        EncodingRow(
            name, "build the model", None, _per_call_us(build, calls), None,
            _cold_call_us(build), None,
        )
    )  # fmt: skip
    body = json_payload[4:]
    loads = lambda: json.loads(body)  # noqa: E731
    rows.append(
        EncodingRow(
            name, "json.loads (no model, baseline)", len(body), None,
            _per_call_us(loads, calls), None, _cold_call_us(loads),
        )
    )  # fmt: skip
    return rows


@dataclass(frozen=True)
class HandoffRow:
    mechanism: str
    p50_us: float
    p99_us: float


def measure_handoff(count: int = 2000) -> list[HandoffRow]:
    """Wake-up latency from one thread to another, as a subscription hands a sample to a reader."""
    rows = []
    for mechanism, simple in (("queue.SimpleQueue (used)", True), ("threading.Condition", False)):
        p50, p99, _ = _percentiles_us(_handoff_ns(simple, count))
        rows.append(HandoffRow(mechanism, p50, p99))
    return rows


def _handoff_ns(simple: bool, count: int) -> list[int]:
    latencies: list[int] = []
    handoff: queue_module.SimpleQueue[int] = queue_module.SimpleQueue()
    condition = threading.Condition()
    box: list[int] = []

    def consume() -> None:
        for _ in range(count):
            if simple:
                stamp = handoff.get(timeout=5.0)
            else:
                with condition:
                    while not box:
                        condition.wait(5.0)
                    stamp = box.pop()
            latencies.append(time.perf_counter_ns() - stamp)

    consumer = threading.Thread(target=consume)
    consumer.start()
    for _ in range(count):
        time.sleep(0.0005)
        if simple:
            handoff.put(time.perf_counter_ns())
        else:
            with condition:
                box.append(time.perf_counter_ns())
                condition.notify()
    consumer.join()
    return latencies


# -- processes --------------------------------------------------------------------------


def _router_process(endpoint: str, ready: Any, stop: Any) -> None:
    with cb.open_session(name="router", mode="router", listen=[endpoint], multicast_scouting=False):
        ready.set()
        stop.wait()


@dataclass(frozen=True)
class Topology:
    router: bool
    endpoint: str

    def open(self, name: str, listen: bool) -> cb.Bus:
        if self.router:
            return cb.open_session(
                name=name, mode="client", connect=[self.endpoint], multicast_scouting=False
            )
        if listen:
            return cb.open_session(
                name=name, mode="peer", multicast_scouting=False, listen=[self.endpoint]
            )
        return cb.open_session(
            name=name, mode="peer", multicast_scouting=False, connect=[self.endpoint]
        )


_STAMP = struct.Struct("<qq")  # monotonic_ns at send, sequence number


def _publisher_process(
    topology: Topology, job: str, args: dict[str, Any], ready: Any, results: Any
) -> None:
    """The publishing side of every measurement, in its own process."""
    with topology.open("bench/publisher", listen=False) as bus:
        ready.wait(30)
        if job == "latency":
            results.put(_publish_latency(bus, **args))
        elif job == "throughput":
            results.put(_publish_throughput(bus, **args))
        elif job == "sustained":
            results.put(_publish_sustained(bus, **args))


def _wait_matched(publishers: Sequence[Any], timeout_s: float = 10.0) -> None:
    """Wait until every publisher (ours or zenoh's own) has a matching subscriber."""

    def matched(publisher: Any) -> bool:
        if isinstance(publisher, cb.Publisher):
            return publisher.matched
        return bool(publisher.matching_status.matching)

    deadline = time.monotonic() + timeout_s
    while not all(matched(pub) for pub in publishers):
        if time.monotonic() > deadline:
            raise cb.DeadlineError(f"the subscriber did not appear within {timeout_s:g} s")
        time.sleep(0.01)


def _sleep_until(t_ns: int) -> None:
    delay = (t_ns - time.monotonic_ns()) / 1e9
    if delay > 0:
        time.sleep(delay)


def _publish_latency(bus: cb.Bus, name: str, count: int, rate_hz: float) -> dict[str, list[int]]:
    """Alternate a typed message and raw bytes of the same size at ``rate_hz`` each.

    Returns, per seq, the send clock before the typed message was built and
    just before it was put, so the subscriber can report both.
    """
    make = MAKERS[name]
    size = len(p.encode(make(0, 0.0)))
    typed = bus.publisher(f"bench/latency/{name}/typed", cb.EVENT)
    raw = bus.session.declare_publisher(
        f"bench/latency/{name}/raw", congestion_control=cb.EVENT.congestion_control
    )
    _wait_matched([typed, raw])
    buffer = bytearray(size)
    period_ns = int(1e9 / rate_hz)
    next_ns = time.monotonic_ns()
    built_ns, put_ns = [], []
    for seq in range(count):
        next_ns += period_ns
        _sleep_until(next_ns)
        _STAMP.pack_into(buffer, 0, time.monotonic_ns(), seq)
        raw.put(bytes(buffer))
        _sleep_until(next_ns + period_ns // 2)
        built_ns.append(time.monotonic_ns())
        message = make(seq, built_ns[-1] / 1e9)
        put_ns.append(time.monotonic_ns())
        typed.put(message)
    raw.undeclare()
    return {"built_ns": built_ns, "put_ns": put_ns}


def _publish_throughput(bus: cb.Bus, name: str, count: int) -> dict[str, int]:
    """Raw bytes, then typed messages, each as fast as BLOCK allows."""
    make = MAKERS[name]
    size = len(p.encode(make(0, 0.0)))
    typed = bus.publisher(f"bench/throughput/{name}/typed", cb.EVENT)
    raw = bus.session.declare_publisher(
        f"bench/throughput/{name}/raw", congestion_control=cb.EVENT.congestion_control
    )
    _wait_matched([typed, raw])
    payload = bytes(size)
    for _ in range(count):
        raw.put(payload)
    time.sleep(0.5)
    for seq in range(count):
        typed.put(make(seq, 0.0))
    raw.undeclare()
    return {"sent": count}


def _publish_sustained(bus: cb.Bus, duration_s: float) -> dict[str, int]:
    """Robot state at 250 Hz and tracker samples at 100 Hz, with the product's stream QoS."""
    robot = bus.publisher(bus.keys.state(p.DeviceId("robot", "r1")), cb.STREAM)
    tracker = bus.publisher(bus.keys.state(p.DeviceId("tracker", "t1")), cb.STREAM)
    _wait_matched([robot, tracker])
    streams = [(robot, robot_state, 4_000_000), (tracker, tracker_sample, 10_000_000)]
    start = time.monotonic_ns()
    next_ns = [start, start]
    sent = [0, 0]
    end = start + int(duration_s * 1e9)
    while True:
        i = 0 if next_ns[0] <= next_ns[1] else 1
        if next_ns[i] >= end:
            break
        _sleep_until(next_ns[i])
        publisher, make, period = streams[i]
        publisher.put(make(sent[i], time.monotonic_ns() / 1e9))
        sent[i] += 1
        next_ns[i] += period
    return {"robot": sent[0], "tracker": sent[1]}


@dataclass
class _Run:
    """A publisher process started for one job, with the subscriber's ready signal."""

    topology: Topology
    job: str
    args: dict[str, Any]

    def __enter__(self) -> _Run:
        context = mp.get_context("spawn")
        self.ready = context.Event()
        self.results = context.Queue()
        self.process = context.Process(
            target=_publisher_process,
            args=(self.topology, self.job, self.args, self.ready, self.results),
            daemon=True,
        )
        self.process.start()
        return self

    def result(self, timeout_s: float) -> dict[str, Any]:
        return self.results.get(timeout=timeout_s)

    def __exit__(self, *_exc: object) -> None:
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()


# -- measurements -----------------------------------------------------------------------


def _percentiles_us(latencies_ns: Sequence[int]) -> tuple[float, float, float]:
    values = np.asarray(latencies_ns, dtype=float) / 1e3
    if values.size == 0:
        return (math.nan,) * 3
    p50, p99, p999 = np.percentile(values, [50.0, 99.0, 99.9])
    return float(p50), float(p99), float(p999)


@dataclass(frozen=True)
class LatencyRow:
    message: str
    path: str
    size_bytes: int
    received: int
    sent: int
    p50_us: float
    p99_us: float
    p999_us: float


def measure_latency(
    bus: cb.Bus, topology: Topology, name: str, count: int, rate_hz: float
) -> list[LatencyRow]:
    """One-way latency of typed messages and raw bytes, interleaved, from another process.

    Raw bytes are timed from ``put`` to the callback. Typed messages are timed
    from ``Publisher.put(message)`` to the decoded message in the reader's
    hand (encode, hop, hand-off, decode: the bus layer's part, compared with
    raw), and also from before the message was built (adds pydantic
    construction and validation on the publishing side).
    """
    model = MODELS[name]
    raw_ns: list[int] = []

    def on_raw(sample: Any) -> None:
        now = time.monotonic_ns()
        raw_ns.append(now - _STAMP.unpack_from(sample.payload.to_bytes())[0])

    raw_sub = bus.session.declare_subscriber(f"bench/latency/{name}/raw", on_raw)
    typed = bus.queue(f"bench/latency/{name}/typed", model, capacity=count + 1)
    received_ns: dict[int, int] = {}
    size = len(p.encode(MAKERS[name](0, 0.0)))
    try:
        with _Run(topology, "latency", {"name": name, "count": count, "rate_hz": rate_hz}) as run:
            run.ready.set()
            deadline = time.monotonic() + count / rate_hz + 30.0
            while len(received_ns) < count and time.monotonic() < deadline:
                try:
                    message = typed.get(1.0)
                except cb.DeadlineError:
                    continue
                received_ns[message.seq] = time.monotonic_ns()
            sent = run.result(30.0)
            time.sleep(0.2)
    finally:
        raw_sub.undeclare()
        typed.close()
    from_put = [t - sent["put_ns"][seq] for seq, t in received_ns.items()]
    from_build = [t - sent["built_ns"][seq] for seq, t in received_ns.items()]
    n, got = len(sent["put_ns"]), len(received_ns)
    return [
        LatencyRow(name, "raw bytes, from put", size, len(raw_ns), n, *_percentiles_us(raw_ns)),
        LatencyRow(name, "typed, from put", size, got, n, *_percentiles_us(from_put)),
        LatencyRow(name, "typed, from build", size, got, n, *_percentiles_us(from_build)),
    ]


@dataclass(frozen=True)
class ThroughputRow:
    message: str
    path: str
    sent: int
    received: int
    msgs_per_s: float


def measure_throughput(
    bus: cb.Bus, topology: Topology, name: str, count: int
) -> list[ThroughputRow]:
    """Messages per second received, publishing as fast as BLOCK allows; typed is decoded."""
    model = MODELS[name]
    raw_times: list[int] = []
    raw_sub = bus.session.declare_subscriber(
        f"bench/throughput/{name}/raw", lambda s: raw_times.append(time.monotonic_ns())
    )
    typed = bus.queue(f"bench/throughput/{name}/typed", model, capacity=count + 1)
    typed_times: list[int] = []
    try:
        with _Run(topology, "throughput", {"name": name, "count": count}) as run:
            run.ready.set()
            deadline = time.monotonic() + 120.0
            while len(typed_times) < count and time.monotonic() < deadline:
                try:  # the publisher process needs a few seconds to start
                    typed.get(2.0 if typed_times else 60.0)
                except cb.DeadlineError:
                    break
                typed_times.append(time.monotonic_ns())
            run.result(30.0)
    finally:
        raw_sub.undeclare()
        typed.close()

    def rate(times: Sequence[int]) -> float:
        if len(times) < 2:
            return math.nan
        return (len(times) - 1) / ((times[-1] - times[0]) / 1e9)

    return [
        ThroughputRow(name, "raw bytes", count, len(raw_times), rate(raw_times)),
        ThroughputRow(name, "typed, decoded", count, len(typed_times), rate(typed_times)),
    ]


@dataclass(frozen=True)
class SustainedRow:
    stream: str
    rate_hz: float
    sent: int
    received: int
    gaps: int
    p50_us: float
    p99_us: float
    max_us: float


def measure_sustained(bus: cb.Bus, topology: Topology, duration_s: float) -> list[SustainedRow]:
    """250 Hz RobotState and 100 Hz TrackerSample for ``duration_s``; counts losses and gaps."""
    streams: dict[str, tuple[p.DeviceId, type[p.StreamMessage], float]] = {
        "robot/r1 state": (p.DeviceId("robot", "r1"), p.RobotState, 250.0),
        "tracker/t1 state": (p.DeviceId("tracker", "t1"), p.TrackerSample, 100.0),
    }
    queues: dict[str, cb.Queue[p.StreamMessage]] = {
        label: bus.queue(bus.keys.state(device), model, capacity=100_000)
        for label, (device, model, _) in streams.items()
    }
    seqs: dict[str, list[int]] = {label: [] for label in streams}
    latencies: dict[str, list[int]] = {label: [] for label in streams}
    stop = threading.Event()

    def drain(label: str) -> None:
        while not stop.is_set() or len(queues[label]):
            try:
                message = queues[label].get(0.2)
            except cb.DeadlineError:
                continue
            latencies[label].append(time.monotonic_ns() - round(message.t_s * 1e9))
            seqs[label].append(message.seq)

    readers = [threading.Thread(target=drain, args=(label,)) for label in streams]
    for reader in readers:
        reader.start()
    try:
        with _Run(topology, "sustained", {"duration_s": duration_s}) as run:
            run.ready.set()
            sent = run.result(duration_s + 60.0)
            time.sleep(0.5)
    finally:
        stop.set()
        for reader in readers:
            reader.join()
        for queue in queues.values():
            queue.close()
    rows = []
    for label, key in (("robot/r1 state", "robot"), ("tracker/t1 state", "tracker")):
        got = seqs[label]
        gaps = sum(1 for a, b in itertools.pairwise(got) if b != a + 1)
        p50, p99, _ = _percentiles_us(latencies[label])
        worst = max(latencies[label], default=0) / 1e3
        rows.append(
            SustainedRow(label, streams[label][2], sent[key], len(got), gaps, p50, p99, worst)
        )
    return rows


def measure_sustained_agents(duration_s: float) -> list[SustainedRow]:
    """The real agents' streams of a `cell.launcher.SimCell` for ``duration_s``.

    The robot moves back and forth the whole time, so that it reports at 250 Hz; the
    tracker samples at its own 100 Hz. What the agents sent is known only from their
    sequence numbers, so "sent" is the span of ``seq`` received and a gap is a loss (on
    the bus, or a tick the agent's thread missed). Latency runs from the sample's device
    time: for the tracker the instant measured; for the robot the instant its report
    describes, which the WebWare model makes about 25 ms old (thesis table 5.4).
    """
    from cell.clients import CellClients, DeviceError
    from cell.geometry import Pose
    from cell.launcher import SimCell

    with SimCell() as cell, cb.open_session(
        cb.deploy_config("controller"), cell_id=cell.cell.id, name="bench",
        connect=[cell.endpoint],
    ) as bus:  # fmt: skip
        clients = CellClients.connect(bus, cell.cell, timeout_s=30.0, stop_robot_on_fault=False)
        robot = clients.robot
        streams: dict[str, tuple[p.DeviceId, type[p.StreamMessage]]] = {
            "robot/r1 state (agent)": (robot.device, p.RobotState),
            "tracker/t1 state (agent)": (clients.tracker.device, p.TrackerSample),
        }
        home = robot.state().T_base_flange.to_pose()
        away = Pose.from_translation([0.0, 0.15, 0.0]) @ home
        moving, stop = threading.Event(), threading.Event()

        def shuttle() -> None:
            target = away
            while not stop.is_set():
                moving.set()
                try:
                    robot.move_l(target, speed_mps=0.1, timeout_s=30.0)
                except DeviceError:
                    return
                target = home if target is away else away

        queues: dict[str, cb.Queue[p.StreamMessage]] = {
            label: bus.queue(bus.keys.state(device), model, capacity=100_000)
            for label, (device, model) in streams.items()
        }
        seqs: dict[str, list[int]] = {label: [] for label in streams}
        latencies: dict[str, list[int]] = {label: [] for label in streams}
        recording = threading.Event()

        def drain(label: str) -> None:
            while not stop.is_set():
                try:
                    message = queues[label].get(0.2)
                except cb.DeadlineError:
                    continue
                if recording.is_set():
                    latencies[label].append(time.monotonic_ns() - round(message.t_s * 1e9))
                    seqs[label].append(message.seq)

        threads = [threading.Thread(target=shuttle, daemon=True)]
        threads += [threading.Thread(target=drain, args=(label,)) for label in streams]
        for thread in threads:
            thread.start()
        moving.wait(10.0)
        time.sleep(0.5)
        recording.set()
        time.sleep(duration_s)
        recording.clear()
        stop.set()
        for thread in threads:
            thread.join(35.0)
        clients.close()
    rows = []
    for label in streams:
        got = seqs[label]
        span = (max(got) - min(got) + 1) if got else 0
        gaps = sum(1 for a, b in itertools.pairwise(got) if b != a + 1)
        p50, p99, _ = _percentiles_us(latencies[label])
        worst = max(latencies[label], default=0) / 1e3
        rows.append(
            SustainedRow(label, len(got) / duration_s, span, len(got), gaps, p50, p99, worst)
        )
    return rows


# -- report -----------------------------------------------------------------------------


def _fmt(value: float, digits: int = 1) -> str:
    return "-" if math.isnan(value) else f"{value:,.{digits}f}"


def main(
    sections: Sequence[str] = SECTIONS,
    latency_messages: int = 5000,
    rate_hz: float = 500.0,
    throughput_messages: int = 50_000,
    duration_s: float = 60.0,
    router: bool = True,
    console: Console | None = None,
    agents: bool = False,
) -> bool:
    """Run the chosen sections and print their tables; False when the sustained test lost data.

    With ``agents`` the sustained section measures the real agents' streams of a
    simulated cell (`measure_sustained_agents`) instead of a synthetic publisher.
    """
    console = console or Console()
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown sections {sorted(unknown)}: choose from {', '.join(SECTIONS)}")
    ok = True
    if "encoding" in sections:
        _print_encodings(console, measure_encodings())
        _print_handoff(console, measure_handoff())
    if agents and "sustained" in sections:
        sections = [s for s in sections if s != "sustained"]
        console.print(
            "[bold]Agents' streams[/bold] of a simulated cell (router and agents as processes, "
            "cell.launcher.SimCell), the robot moving back and forth throughout."
        )
        rows = measure_sustained_agents(duration_s)
        ok = _print_sustained(console, rows, duration_s, "the agents' streams")
    if not set(sections) & {"latency", "throughput", "sustained"}:
        return ok
    topology = Topology(router=router, endpoint=cb.free_endpoint())
    context = mp.get_context("spawn")
    router_ready, router_stop = context.Event(), context.Event()
    router_process = None
    if router:
        router_process = context.Process(
            target=_router_process, args=(topology.endpoint, router_ready, router_stop)
        )
        router_process.start()
        router_ready.wait(30)
    where = "through a router process" if router else "peer to peer"
    console.print(
        f"[bold]Bus on loopback {where}[/bold], publisher in a separate process; "
        "one-way latency from time.monotonic_ns() stamped by the publisher (one clock)."
    )
    try:
        with topology.open("bench/subscriber", listen=True) as bus:
            if "latency" in sections:
                latency_rows: list[LatencyRow] = []
                for name in MAKERS:
                    latency_rows += measure_latency(bus, topology, name, latency_messages, rate_hz)
                _print_latency(console, latency_rows, rate_hz)
            if "throughput" in sections:
                throughput_rows: list[ThroughputRow] = []
                for name in MAKERS:
                    throughput_rows += measure_throughput(bus, topology, name, throughput_messages)
                _print_throughput(console, throughput_rows)
            if "sustained" in sections:
                sustained = measure_sustained(bus, topology, duration_s)
                ok = _print_sustained(console, sustained, duration_s)
    finally:
        if router_process is not None:
            router_stop.set()
            router_process.join(10)
    return ok


def _print_encodings(console: Console, rows: list[EncodingRow]) -> None:
    table = Table(
        title="Encodings: µs per call, hot (tight loop, best of 5) and cold (every 2 ms, median)"
    )
    columns = ("message", "encoding", "bytes", "encode", "decode", "total", "encode cold",
               "decode cold", "total cold")  # fmt: skip
    for column in columns:
        table.add_column(column, justify="left" if column in ("message", "encoding") else "right")

    def cell(*values: float | None) -> str:
        present = [v for v in values if v is not None]
        return _fmt(sum(present), 1) if present else ""

    for row in rows:
        table.add_row(
            row.message,
            row.encoding,
            "" if row.size_bytes is None else str(row.size_bytes),
            cell(row.encode_us),
            cell(row.decode_us),
            cell(row.encode_us, row.decode_us),
            cell(row.encode_cold_us),
            cell(row.decode_cold_us),
            cell(row.encode_cold_us, row.decode_cold_us),
        )
    console.print(table)
    if _msgpack() is None:
        console.print(
            "msgpack is not installed, so its rows are left out: pip install 'cell[bench]'",
            markup=False,
        )


def _print_handoff(console: Console, rows: list[HandoffRow]) -> None:
    table = Table(title="Hand-off between two threads, µs (a sample every 0.5 ms)")
    for column in ("mechanism", "p50", "p99"):
        table.add_column(column, justify="left" if column == "mechanism" else "right")
    for row in rows:
        table.add_row(row.mechanism, _fmt(row.p50_us), _fmt(row.p99_us))
    console.print(table)


def _print_latency(console: Console, rows: list[LatencyRow], rate_hz: float) -> None:
    table = Table(title=f"One-way latency, µs ({rate_hz:g} Hz typed + {rate_hz:g} Hz raw)")
    for column in ("message", "path", "bytes", "received", "p50", "p99", "p99.9", "p50 / raw"):
        table.add_column(column, justify="left" if column in ("message", "path") else "right")
    for group in (rows[i : i + 3] for i in range(0, len(rows), 3)):
        raw = group[0]
        for row in group:
            ratio = row.p50_us / raw.p50_us if raw.p50_us > 0 else math.nan
            table.add_row(
                row.message,
                row.path,
                str(row.size_bytes),
                f"{row.received}/{row.sent}",
                _fmt(row.p50_us),
                _fmt(row.p99_us),
                _fmt(row.p999_us),
                "" if row is raw else f"{_fmt(ratio, 2)}×",
            )
    console.print(table)
    console.print("target: typed from put ≤ 1.5× raw at p50")


def _print_throughput(console: Console, rows: list[ThroughputRow]) -> None:
    table = Table(title="Throughput, BLOCK, publishing as fast as possible")
    for column in ("message", "path", "received", "msgs/s", "ratio"):
        table.add_column(column, justify="left" if column in ("message", "path") else "right")
    for raw, typed in zip(rows[::2], rows[1::2], strict=True):
        ratio = raw.msgs_per_s / typed.msgs_per_s if typed.msgs_per_s > 0 else math.nan
        for row, shown in ((raw, ""), (typed, f"{_fmt(ratio, 1)}× slower")):
            table.add_row(
                row.message,
                row.path,
                f"{row.received}/{row.sent}",
                _fmt(row.msgs_per_s, 0),
                shown,
            )
    console.print(table)


def _print_sustained(
    console: Console, rows: list[SustainedRow], duration_s: float, what: str = "typed"
) -> bool:
    table = Table(title=f"Sustained cell rates for {duration_s:g} s, stream QoS (DROP), {what}")
    for column in (
        "stream",
        "Hz",
        "sent",
        "received",
        "lost",
        "gaps",
        "p50 µs",
        "p99 µs",
        "max µs",
    ):
        table.add_column(column, justify="left" if column == "stream" else "right")
    ok = True
    for row in rows:
        lost = row.sent - row.received
        ok = ok and lost == 0 and row.gaps == 0
        table.add_row(
            row.stream,
            f"{row.rate_hz:g}",
            str(row.sent),
            str(row.received),
            str(lost),
            str(row.gaps),
            _fmt(row.p50_us),
            _fmt(row.p99_us),
            _fmt(row.max_us),
        )
    console.print(table)
    console.print("lost nothing" if ok else "[red]LOST SAMPLES[/red]")
    return ok
