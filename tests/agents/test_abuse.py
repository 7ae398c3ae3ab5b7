"""The cell tried from the network as an attacker or a careless second user would (issue 15).

One in-process cell serves the module (`inprocess.InProcessCell`); a plain session plays
the other user. Each test leaves the cell as it found it: agents running, the e-stop reset.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh
from inprocess import InProcessCell, wait_until

from cell import protocol as p
from cell.bus import ESTOP, Bus, CommandError
from cell.clients import CellClients, DeviceError, DeviceLost, DeviceRefused
from cell.geometry import Pose, pose_error
from cell.pose_model import PoseModel
from cell.protocol.examples import example_request
from cell.realtime import RealtimeConfig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cell() -> Iterator[InProcessCell]:
    with InProcessCell() as cell:
        yield cell


@pytest.fixture(scope="module")
def controller(cell: InProcessCell) -> Iterator[Bus]:
    with cell.session("controller") as bus:
        yield bus


@pytest.fixture(scope="module")
def clients(cell: InProcessCell, controller: Bus) -> Iterator[CellClients]:
    clients = CellClients.connect(controller, cell.cell, timeout_s=30.0)
    yield clients
    clients.close()


@pytest.fixture(scope="module")
def intruder(cell: InProcessCell) -> Iterator[Bus]:
    """A plain session with the default config, as any user on the network has."""
    with cell.session("intruder") as bus:
        yield bus


class Faults:
    def __init__(self, clients: CellClients) -> None:
        self.seen: list[DeviceError] = []
        clients.on_fault(self.seen.append)

    def wait(self, device: str, kind: type[DeviceError], timeout_s: float = 10.0) -> DeviceError:
        found: list[DeviceError] = []

        def arrived() -> bool:
            found[:] = [f for f in self.seen if f.device == device and isinstance(f, kind)]
            return bool(found)

        wait_until(arrived, timeout_s, f"{kind.__name__} of {device}: {self.seen}")
        return found[0]


@pytest.fixture(scope="module")
def faults(clients: CellClients) -> Faults:
    return Faults(clients)


@pytest.fixture
def fresh(cell: InProcessCell, clients: CellClients, faults: Faults) -> Iterator[CellClients]:
    """Every agent running, the e-stop reset, the robot standing still."""
    for device in clients.devices:
        if device.name not in cell.agents:
            cell.start(device.name)
    cell.reset_estop()
    wait_until(
        lambda: all(d.present and d.fault is None for d in clients.devices),
        20.0,
        "every device present",
    )
    wait_until(lambda: not (clients.plc.estop() or p.EStop(active=True, source="")).active)
    wait_until(lambda: not clients.robot.state().moving)
    assert clients.holder is not None
    clients.robot.take_lease(clients.holder)  # again, if a test restarted the robot agent
    faults.seen.clear()
    yield clients
    cell.reset_estop()


def agents_follow_a_raised_estop(cell: InProcessCell, clients: CellClients) -> None:
    clients.plc.raise_estop("test", source="test")
    try:
        wait_until(
            lambda: all(a.estop_active for a in cell.agents.values()),
            5.0,
            "every agent follows the e-stop: "
            + ", ".join(f"{n} {a.estop_active}" for n, a in cell.agents.items()),
        )
    finally:
        cell.reset_estop()


# -- readers never die ---------------------------------------------------------------------


def test_one_garbage_sample_on_the_estop_key_leaves_every_agent_following_it(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    intruder.session.put(intruder.keys.estop(), b"garbage")
    time.sleep(0.3)
    assert not any(a.failed.is_set() for a in cell.agents.values())
    agents_follow_a_raised_estop(cell, fresh)


def test_one_garbage_sample_on_the_robot_state_does_not_end_the_plc_agent(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    intruder.session.put(intruder.keys.state(fresh.robot.device), b"garbage")
    time.sleep(0.5)
    failed = {n: a.failure for n, a in cell.agents.items() if a.failed.is_set()}
    assert not failed


def test_the_controllers_monitor_survives_garbage_on_the_estop_key(
    cell: InProcessCell, fresh: CellClients, faults: Faults, intruder: Bus
) -> None:
    intruder.session.put(intruder.keys.estop(), b"garbage")
    time.sleep(0.3)
    cell.stop("tracker/t1")
    faults.wait("tracker/t1", DeviceLost, 5.0)


def test_a_flood_of_valid_estop_messages_leaves_every_follower_alive(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    key = intruder.keys.estop()
    payload = p.encode(p.EStop(active=False, source="plc/p1"))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        for _ in range(500):
            intruder.session.put(key, payload)
    assert not any(a.failed.is_set() for a in cell.agents.values())
    # the flood starved this one process (router, agents and controller share it); once
    # it is over every stream is fresh again
    wait_until(lambda: all(d.fault is None for d in fresh.devices), 10.0, "streams fresh")
    agents_follow_a_raised_estop(cell, fresh)


# -- the e-stop ----------------------------------------------------------------------------


def test_a_forged_clear_does_not_clear_the_estop_in_the_robot_agent(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    fresh.plc.raise_estop("test", source="test")
    robot = cell.agents["robot/r1"]
    wait_until(lambda: robot.estop_active)
    intruder.put(intruder.keys.estop(), p.EStop(active=False, source="plc/p1"), ESTOP)
    time.sleep(0.5)
    assert robot.estop_active


def test_a_bus_client_cannot_clear_the_estop(fresh: CellClients, intruder: Bus) -> None:
    fresh.plc.raise_estop("test", source="test")
    wait_until(lambda: fresh.plc.image().estop)
    with pytest.raises(CommandError) as refused:
        intruder.call(
            fresh.plc.device, "estop", p.EStopRequest(active=False, source="intruder"), 5.0
        )
    assert refused.value.code == "estop"
    time.sleep(0.3)
    assert fresh.plc.image().estop


def test_the_robot_refuses_motion_without_the_plcs_heartbeat(
    cell: InProcessCell, fresh: CellClients
) -> None:
    robot = fresh.robot
    start = robot.state().T_base_flange.to_pose()
    cell.stop("plc/p1")
    time.sleep(1.0)
    with pytest.raises(DeviceRefused) as refused:
        robot.move_l(Pose.from_translation([0.0, 0.0, 0.05]) @ start, speed_mps=0.1)
    assert refused.value.code == "estop"
    assert pose_error(robot.state().T_base_flange.to_pose(), start).position_m < 1e-3


# -- one owner for the robot -------------------------------------------------------------------


def test_a_rogue_controller_token_does_not_keep_a_move_running_after_its_controller_died(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    intruder.declare_token(intruder.keys.alive(p.DeviceId("controller", "rogue")))
    fresh.robot.release_lease()  # this module's controller lets another one take the cell
    other = cell.session("controller/other")
    try:
        mover = CellClients.connect(other, cell.cell, timeout_s=20.0, stop_robot_on_fault=False)
        start = fresh.robot.state().T_base_flange.to_pose()
        target = Pose.from_translation([0.0, 0.3, 0.0]) @ start
        outcome: list[object] = []

        def move() -> None:
            try:
                outcome.append(mover.robot.move_l(target, speed_mps=0.1, timeout_s=30.0))
            except Exception as exc:  # its session closes under it
                outcome.append(exc)

        thread = threading.Thread(target=move)
        thread.start()
        wait_until(lambda: fresh.robot.state().moving)
        time.sleep(0.3)
        died = fresh.robot.state().T_base_flange.to_pose()
        other.close()  # the controller dies; the rogue token stays
        thread.join(30.0)
        wait_until(lambda: not fresh.robot.state().moving, 20.0)
        end = fresh.robot.state().T_base_flange.to_pose()
        travel = pose_error(died, end).position_m
        assert travel < 0.1, f"the robot went on {travel * 1e3:.0f} mm after its controller died"
    finally:
        other.close()
        assert fresh.holder is not None
        wait_until(lambda: fresh.robot.lease is None)
        fresh.robot.take_lease(fresh.holder)


def test_a_second_controller_is_refused_naming_who_holds_the_cell(
    cell: InProcessCell, fresh: CellClients
) -> None:
    with cell.session("controller/second") as second, pytest.raises(DeviceError) as refused:
        CellClients.connect(second, cell.cell, timeout_s=10.0).close()
    assert "held by" in str(refused.value)


def test_a_duplicate_agent_id_is_refused(cell: InProcessCell, fresh: CellClients) -> None:
    from devices.process import build_agent

    with cell.session("robot/r1", "robot") as bus:
        agent = build_agent(bus, "robot", "r1", cell.cell, "sim")
        try:
            with pytest.raises(Exception, match="already"):
                agent.start()
        finally:
            agent.close()
    assert fresh.robot.present


def test_a_lost_robot_agent_raises_the_estop_through_the_plc(
    cell: InProcessCell, fresh: CellClients, faults: Faults
) -> None:
    cell.stop("robot/r1")
    faults.wait("robot/r1", DeviceLost)
    wait_until(lambda: fresh.plc.image().estop, 5.0, "the PLC's e-stop raised")


# -- bounded resources --------------------------------------------------------------------------


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


QUERIES = 4000


def test_a_burst_of_queries_is_answered_busy_and_memory_stays_flat(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    from cell.bus.service import MAX_PENDING

    key = intruder.keys.cmd(fresh.robot.device, "set_tool")
    big = p.encode(p.SetTool.model_construct(name="x" * 50_000))  # out of range: refused
    small = p.encode(p.SetTool(name="tool9"))  # well-formed, without the lease: refused
    codes: list[str] = []

    def answered(reply: object) -> None:
        err = reply.err  # type: ignore[attr-defined]
        codes.append("ok" if err is None else p.decode(err.payload.to_bytes(), p.ErrorReply).code)

    robot_bus = cell.agents["robot/r1"].bus
    served = next(o for o in robot_bus._owned if getattr(o, "key", None) == key)
    waiting: list[int] = []
    done = threading.Event()

    def watch() -> None:
        while not done.wait(0.001):
            waiting.append(served._lane.pending)

    watcher = threading.Thread(target=watch)
    watcher.start()
    before = _rss_mb()
    try:
        for i in range(QUERIES):
            intruder.session.get(key, answered, payload=big if i % 2 else small, timeout=60.0)
        wait_until(lambda: len(codes) == QUERIES, 60.0, f"every query answered ({len(codes)})")
    finally:
        done.set()
        watcher.join()
    grown = _rss_mb() - before
    assert set(codes) <= {"bad_request", "busy", "lease"}, set(codes)
    assert max(waiting) <= MAX_PENDING  # what waits is bounded; the rest was answered busy
    dropped = robot_bus.dropped()[key]
    assert dropped.get("undecodable", 0) + dropped.get("overflow", 0) >= QUERIES // 2
    fresh.robot.set_tool("tool0", Pose.identity(), timeout_s=5.0)  # the holder's goes through
    # this process holds the router and the querier too, whose buffers carry the 100 MB sent
    assert grown < 100, f"memory grew {grown:.0f} MB"


# -- fuzz and flood, driven from cell.protocol's own lists ------------------------------------
#
# Every stream of `cell.protocol.streams` and every command of COMMANDS and SIM_COMMANDS gets
# garbage of every kind, then a short flood; afterwards every agent is still running, the
# readers counted what they dropped, and the cell still works. A key added to the protocol
# is covered without being listed here.

HEADER = p.encode(p.Empty())[: p.HEADER_SIZE]


def _mutations(body: bytes) -> list[tuple[str, bytes]]:
    """The JSON ``body`` with one value at a time pushed out of range."""
    import json

    data = json.loads(body)
    leaves: list[tuple[tuple[object, ...], object]] = []

    def walk(value: object, path: tuple[object, ...]) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, (*path, k))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                walk(v, (*path, i))
        else:
            leaves.append((path, value))

    walk(data, ())
    fresh_seq = itertools.count(10_000_000)  # readers skip a seq they have seen: each is new

    def replaced(path: tuple[object, ...], new: object) -> bytes:
        copy = json.loads(body)
        if isinstance(copy, dict) and "seq" in copy and path != ("seq",):
            copy["seq"] = next(fresh_seq)
        target = copy
        for step in path[:-1]:
            target = target[step]
        target[path[-1]] = new
        return json.dumps(copy).encode()

    out = []
    for path, value in leaves:
        if not path:
            continue
        where = ".".join(str(step) for step in path)
        if isinstance(value, bool):
            variants: list[object] = [not value]
        elif isinstance(value, int):
            variants = [2**62, -1]
        elif isinstance(value, float):
            variants = [1e308, -1e308]
        elif isinstance(value, str):
            variants = ["x" * 5000]
        else:
            variants = [0]
        out += [(f"{where} = {str(v)[:12]}", replaced(path, v)) for v in variants]
    return out


def bad_payloads(sample: bytes | None) -> list[tuple[str, bytes]]:
    payloads = [
        ("empty", b""),
        ("not a cell message", b"garbage \x00\xff"),
        ("header only", HEADER),
        ("another major version", b"cj\x09\x00{}"),
        ("another encoding", b"cx\x01\x04{}"),
        ("truncated JSON", HEADER + b'{"seq": 1, "t_s'),
        ("JSON of another shape", HEADER + b"[1, 2, 3]"),
        ("not UTF-8", HEADER + b'{"\xff\xfe": 1}'),
        ("deep nesting", HEADER + b"[" * 5000 + b"]" * 5000),
        ("oversized", HEADER + b'{"x": "' + b"x" * (2 << 20) + b'"}'),
    ]
    if sample is not None:
        body = sample[p.HEADER_SIZE :]
        payloads += [(name, HEADER + mutated) for name, mutated in _mutations(body)]
    return payloads


def _samples(cell: InProcessCell, bus: Bus, keys: list[str], seconds: float) -> dict[str, bytes]:
    """One real payload of each key expression, as the cell publishes it now."""
    found: dict[str, bytes] = {}
    subscribers = [
        bus.session.declare_subscriber(
            key, lambda s, key=key: found.setdefault(key, s.payload.to_bytes())
        )
        for key in keys
    ]
    time.sleep(seconds)
    for subscriber in subscribers:
        subscriber.undeclare()
    return found


def _cell_works(cell: InProcessCell, clients: CellClients) -> None:
    failed = {n: a.failure for n, a in cell.agents.items() if a.failed.is_set()}
    assert not failed, failed
    wait_until(lambda: all(d.present and d.fault is None for d in clients.devices), 20.0)
    cell.reset_estop()
    wait_until(
        lambda: not clients.plc.estop_status().active,
        10.0,
        f"the e-stop clear: {clients.plc.estop_status()} {clients.plc.estop()}",
    )
    assert clients.sim is not None
    clients.sim.reset(1)  # forged truth may have moved simulated bodies; the real cell's is real
    assert clients.holder is not None
    clients.robot.take_lease(clients.holder)  # the robot agent may have been restarted
    clients.tracker.start()
    clients.tracker.wait_ok(15.0)
    assert clients.tracker.measure(samples=3, timeout_s=10.0).n == 3
    assert clients.plc.set_outputs(spindle_on=False).outputs["spindle_on"] is False
    start = clients.robot.state().T_base_flange.to_pose()
    clients.robot.move_l(Pose.from_translation([0.0, 0.0, 0.005]) @ start, speed_mps=0.05)


EXTRA_SAMPLES: dict[str, p.Message] = {  # streams nobody publishes while the cell is idle
    "event": p.DeviceEvent(t_s=0.0, text="x"),
    "controller/event": p.RunFinished(t_s=0.0, run_id="r", status="completed"),
    "realtime": p.RealtimeState(seq=0, t_s=0.0, state="active", correction_m=(1e-5, 0.0, 0.0)),
}


def _owner(key: str) -> str | None:
    """The kind of agent that publishes on a concrete key (docs/simulation.md, who owns what)."""
    parsed = p.parse_key(key)
    if parsed.channel == "estop":
        return "plc"
    if parsed.device is not None and parsed.channel in ("state", "sim", "realtime"):
        return parsed.device.kind
    if parsed.body is not None:
        if parsed.body == "reflector":
            return "tracker"
        return "module" if parsed.body.endswith(".capto") and "-" in parsed.body else "robot"
    return None


def test_every_reader_survives_garbage_on_every_stream(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    """Garbage and out-of-range values on every stream. A latest-value reader reads only the
    newest sample, so each kind's own publisher is stopped while its streams are fuzzed:
    every bad sample is then the one the readers see, one at a time."""
    streams = p.streams(intruder.keys)
    concrete: dict[str, bytes] = {}  # concrete key -> a real payload on it

    def capture(sample: zenoh.Sample) -> None:
        concrete.setdefault(str(sample.key_expr), sample.payload.to_bytes())

    subscribers = [intruder.session.declare_subscriber(k, capture) for k, _ in streams]
    time.sleep(1.0)
    for subscriber in subscribers:
        subscriber.undeclare()
    for wildcard, _ in streams:  # streams nobody publishes while the cell is idle
        pattern = zenoh.KeyExpr(wildcard)
        published = any(pattern.intersects(zenoh.KeyExpr(k)) for k in concrete)
        for suffix, message in EXTRA_SAMPLES.items():
            if wildcard.endswith(suffix) and not published:
                concrete[wildcard] = p.encode(message)
    owned: dict[str | None, list[str]] = {}
    for key in concrete:
        owner = _owner(key) if "*" not in key else None
        owned.setdefault(owner, []).append(key)
    for kind, keys in owned.items():
        names = [n for n in cell.agents if kind is not None and n.startswith(f"{kind}/")]
        for name in names:
            cell.stop(name)
        for key in keys:
            for _, payload in bad_payloads(concrete[key]):
                intruder.session.put(key, payload)
                time.sleep(0.015 if kind is not None else 0.0)  # each one read
        failed = {n: a.failure for n, a in cell.agents.items() if a.failed.is_set()}
        assert not failed, f"fuzzing the streams of {kind}: {failed}"
        for name in names:
            cell.start(name)
    counted = {key: c for key, c in fresh.bus.dropped().items() if c}
    assert counted, "the controller's readers counted nothing they dropped"
    _cell_works(cell, fresh)


def test_every_command_answers_garbage_and_its_agent_lives_on(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    keys = intruder.keys
    devices = {d.device.kind: [d.device] for d in fresh.devices}
    devices["module"] = [d.device for d in fresh.devices if d.device.kind == "module"]
    targets: list[tuple[str, type[p.Message]]] = [
        (keys.cmd(device, verb), command.request)
        for (kind, verb), command in p.COMMANDS.items()
        for device in devices.get(kind, [])
    ]
    targets += [(keys.sim_cmd(verb), request) for verb, (request, _) in p.SIM_COMMANDS.items()]
    answers: list[tuple[str, str, str]] = []
    for key, request in targets:
        for name, payload in bad_payloads(p.encode(example_request(request))):
            replies = intruder.session.get(key, payload=payload, timeout=10.0)
            for reply in replies:
                code = "ok"
                if reply.err is not None:
                    raw = reply.err.payload.to_bytes()
                    try:
                        code = p.decode(raw, p.ErrorReply).code
                    except ValueError:
                        code = raw.decode("utf-8", "replace")  # zenoh's own, e.g. Timeout
                answers.append((key, name, code))
    asked = {  # every garbage payload, each example's mutations too, gets an answer
        (key, name)
        for key, request in targets
        for name, _ in bad_payloads(p.encode(example_request(request)))
    }
    unanswered = {(k, n) for k, n in asked if not any(a[:2] == (k, n) for a in answers)}
    assert not unanswered, sorted(unanswered)[:10]
    wrong = [a for a in answers if a[2] == "internal" or "Timeout" in a[2]]  # zenoh's own
    assert not wrong, wrong
    _cell_works(cell, fresh)


def test_every_reader_and_queryable_lives_through_a_flood(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    streams = p.streams(intruder.keys)
    samples = _samples(cell, intruder, [key for key, _ in streams], 1.0)
    for key, _ in streams:
        payload = samples.get(key, b"garbage")
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            for _ in range(200):
                intruder.session.put(key, payload)
    for (kind, verb), _command in p.COMMANDS.items():
        for device in (d.device for d in fresh.devices if d.device.kind == kind):
            for _ in range(300):
                intruder.session.get(intruder.keys.cmd(device, verb), lambda _r: None, payload=b"")
    for verb in p.SIM_COMMANDS:
        for _ in range(300):
            intruder.session.get(intruder.keys.sim_cmd(verb), lambda _r: None, payload=b"")
    _cell_works(cell, fresh)


def test_a_flood_of_liveliness_tokens_is_bounded(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    from cell.bus.liveliness import MAX_TRACKED

    liveliness = intruder.session.liveliness()
    tokens = [
        liveliness.declare_token(intruder.keys.alive(p.DeviceId("controller", f"t{i}")))
        for i in range(MAX_TRACKED + 200)
    ]
    tokens += [liveliness.declare_token(f"{intruder.keys.root}/alive/robot/x/y/z")]
    time.sleep(1.0)
    for token in tokens:
        token.undeclare()
    robot = cell.agents["robot/r1"]
    assert len(robot._controllers.alive()) <= MAX_TRACKED
    _cell_works(cell, fresh)


def test_the_armed_real_time_loop_counts_garbage_on_its_tracker_stream_and_ends_with_the_estop(
    cell: InProcessCell, fresh: CellClients, intruder: Bus
) -> None:
    """The loop's reader in the robot agent drops and counts what is not a measurement and
    lives on; an e-stop disarms the loop (it moves the robot at rest too), and the next
    ``realtime_stop`` says why. A correction of at most 10 µm: the frames are nominal."""
    tracker = p.DeviceId("tracker", fresh.tracker.device.id)
    state_key = intruder.keys.state(tracker)
    sample = _samples(cell, intruder, [state_key], 0.5).get(state_key)
    assert sample is not None, "the tracker publishes"
    robot = cell.agents[f"robot/{fresh.robot.device.id}"]
    request = p.RealtimeStart(
        # a stream held up by this busy process must not stop the loop before the e-stop does
        config=RealtimeConfig(
            max_correction_m=1e-5, max_step_m=1e-6, hold_after_s=10.0, stop_after_s=30.0
        ),
        T_world_base=PoseModel(position_m=(0.0, 0.0, 0.0)),
        T_flange_target=PoseModel(position_m=(0.0, 0.0, 0.1)),
        tracker=tracker.id,
    )
    without_lease = request.model_copy(update={"lease": "forged"})
    with pytest.raises(DeviceRefused, match="realtime_start refused") as refused:
        fresh.robot._call("realtime_start", without_lease, 5.0)
    assert refused.value.code == "lease"
    fresh.robot.realtime_start(request)
    runner = robot._realtime._runner
    assert runner is not None
    for _, payload in bad_payloads(sample):
        intruder.session.put(state_key, payload)
        time.sleep(0.005)
    wait_until(lambda: runner.dropped > 10, 10.0, f"the loop's reader counted {runner.dropped}")
    assert not robot.failed.is_set(), robot.failure
    assert robot._realtime.armed_by is not None  # garbage does not disarm it
    fresh.plc.raise_estop("test", source="test")
    try:
        wait_until(lambda: robot._realtime.armed_by is None, 5.0, "the e-stop disarms the loop")
        summary = fresh.robot.realtime_stop()
        assert summary.stopped is not None
        assert "e-stop" in summary.stopped
        assert summary.dropped_samples >= 10
        assert summary.cycles > 0
        with pytest.raises(DeviceRefused, match="no real-time loop is armed"):
            fresh.robot.realtime_stop()
    finally:
        cell.reset_estop()
    _cell_works(cell, fresh)


def test_the_real_time_loop_ends_with_the_lease_that_armed_it(
    cell: InProcessCell, fresh: CellClients
) -> None:
    """The loop corrects the robot at rest too: it ends when its owner gives the cell up."""
    robot = cell.agents[f"robot/{fresh.robot.device.id}"]
    fresh.robot.realtime_start(
        p.RealtimeStart(
            config=RealtimeConfig(max_correction_m=1e-5, hold_after_s=10.0, stop_after_s=30.0),
            T_world_base=PoseModel(position_m=(0.0, 0.0, 0.0)),
            T_flange_target=PoseModel(position_m=(0.0, 0.0, 0.1)),
            tracker=fresh.tracker.device.id,
        )
    )
    assert robot._realtime.armed_by is not None
    fresh.robot.release_lease()
    wait_until(lambda: robot._realtime.armed_by is None, 5.0, "the released lease disarms it")
    summary = fresh.robot.realtime_stop()  # no lease needed, like stop
    assert summary.stopped is not None
    assert "lease" in summary.stopped
    assert fresh.holder is not None
    fresh.robot.take_lease(fresh.holder)
    _cell_works(cell, fresh)
