"""Keys, messages and the wire format of cell.protocol."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from pytransform3d import rotations as pr

from cell import protocol as p
from cell.geometry import Pose
from cell.pose_model import PoseModel

R1 = p.DeviceId("robot", "r1")
T1 = p.DeviceId("tracker", "t1")


def _pose(rng: np.random.Generator) -> PoseModel:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return PoseModel(position_m=tuple(rng.normal(size=3)), quat_wxyz=tuple(q))


def _examples() -> list[p.Message]:
    rng = np.random.default_rng(0)
    pose = _pose(rng)
    return [
        p.TrackerSample(
            seq=7,
            t_s=1.25,
            target="refl-1",
            mode="6dof",
            status="ok",
            T_world_reflector=pose,
            sigma_position_m=1e-5,
        ),
        p.TrackerSample(
            seq=8, t_s=1.26, target="smr", mode="3dof", status="ok", position_m=(1.0, 2.0, 3.0)
        ),
        p.TrackerSample(seq=9, t_s=1.27, target="smr", mode="3dof", status="beam_broken"),
        p.TrackerMeasure(samples=20),
        p.RobotState(
            seq=1,
            t_s=0.004,
            T_base_flange=pose,
            joints_rad=(0.1,) * 6,
            moving=True,
            settled=False,
            fault="axis 3 overheated",
        ),
        p.MoveRequest(
            T_base_flange=pose, speed_mps=0.05, zone_m=None, configuration=(-1, 0, -1, 0)
        ),
        p.MotionResult(T_base_flange=pose, joints_rad=(0.0,) * 6, duration_s=2.5),
        p.SetTool(name="chuck", T_flange_tool=pose, mass_kg=12.0),
        p.SoftServo(active=True),
        p.ProcessImage(
            seq=1000,
            t_s=1.0,
            slaves={"EK1100": "OP", "EL1008": "SAFEOP"},
            working_counter=3,
            expected_working_counter=3,
            inputs={"spindle_on": True},
            outputs={"feed": False},
        ),
        p.SetOutputs(outputs={"feed": True}),
        p.OutputsApplied(outputs={"feed": True}, cycle=1001),
        p.EStop(active=True, source="plc/p1", reason="door open", t_s=3.0),
        p.ModuleState(seq=0, t_s=0.0, id="hexapod-1", kind="hexapod", locked=True, docked=False),
        p.BodyPose(seq=3, t_s=0.1, body="flange", T_world_body=pose),
        p.ErrorReply(device="robot/r1", code="unreachable", reason="outside the work envelope"),
        p.DeviceEvent(t_s=1.0, level="warning", code="beam", text="beam broken for 0.3 s"),
        p.MountReflector(target="refl-1", body="c2"),
        p.Ack(detail="done"),
        p.Empty(),
        p.MovePath(
            path=p.PathModel(
                segments=[
                    p.LineModel(start_m=(1.0, 0.0, 1.0), end_m=(1.1, 0.0, 1.0)),
                    p.ArcModel(
                        centre_m=(1.1, 0.1, 1.0),
                        start_m=(1.1, 0.0, 1.0),
                        normal=(0.0, 0.0, 1.0),
                        sweep_rad=-6.5,
                    ),
                ],
                quat_wxyz=[pose.quat_wxyz] * 3,
            ),
            T_flange_tcp=pose,
            speed_mps=0.0167,
            lease="lease-1",
        ),
        p.RealtimeStart(T_world_base=pose, T_flange_target=pose, lease="lease-1"),
        p.RealtimeState(seq=4, t_s=2.0, state="hold", error_m=(1e-5, 0.0, -2e-5), age_s=0.03),
        p.RealtimeSummary(
            cycles=250,
            late_cycles=0,
            stale_cycles=3,
            dropped_samples=1,
            error_rms_m=1e-5,
            error_p95_m=2e-5,
            error_max_m=4e-5,
            period_s={"p50": 0.004, "max": 0.0061},
        ),
    ]


# -- keys -------------------------------------------------------------------------------


def test_keys_are_rooted_at_the_cell_and_parse_back() -> None:
    keys = p.Keys("lab")
    assert keys.state(R1) == "cell/lab/robot/r1/state"
    assert keys.cmd(R1, "move_l") == "cell/lab/robot/r1/cmd/move_l"
    assert keys.alive(p.DeviceId("controller", "main")) == "cell/lab/alive/controller/main"
    cases = {
        keys.state(R1): p.ParsedKey("lab", "state", R1),
        keys.event(T1): p.ParsedKey("lab", "event", T1),
        keys.cmd(R1, "move_l"): p.ParsedKey("lab", "cmd", R1, verb="move_l"),
        keys.alive(T1): p.ParsedKey("lab", "alive", T1),
        keys.estop(): p.ParsedKey("lab", "estop"),
        keys.controller_event(): p.ParsedKey("lab", "controller_event"),
        keys.sim_body("flange"): p.ParsedKey("lab", "sim", body="flange"),
        keys.sim_cmd("mount_reflector"): p.ParsedKey("lab", "sim", verb="mount_reflector"),
    }
    for key, parsed in cases.items():
        assert p.parse_key(key) == parsed


def test_wildcards_cover_the_concrete_keys() -> None:
    import zenoh

    keys = p.Keys("lab")
    pairs = [
        (keys.alive_all(), keys.alive(R1)),
        (keys.states(), keys.state(T1)),
        (keys.states("robot"), keys.state(R1)),
        (keys.events(), keys.event(R1)),
        (keys.sim_all(), keys.sim_body("capto")),
        (keys.sim_bodies(), keys.sim_body("capto")),
        (keys.alive_kind("controller"), keys.alive(p.DeviceId("controller", "main"))),
    ]
    for wildcard, concrete in pairs:
        assert zenoh.KeyExpr(wildcard).includes(concrete)
    assert not zenoh.KeyExpr(keys.states("robot")).includes(keys.state(T1))
    assert not zenoh.KeyExpr(keys.alive_kind("controller")).includes(keys.alive(R1))
    for device_wildcard in (keys.states(), keys.events(), keys.alive_all()):
        assert not zenoh.KeyExpr(device_wildcard).includes(keys.sim_body("flange"))


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: p.Keys("lab/2"), "cell id 'lab/2' cannot be part of a key"),
        (lambda: p.Keys("lab").state(p.DeviceId("robot", "r*")), "device id 'r\\*'"),
        (lambda: p.Keys("lab").state(p.DeviceId("drill", "d1")), "unknown device kind 'drill'"),
        (lambda: p.Keys("lab").cmd(R1, "move l"), "command verb 'move l'"),
        (lambda: p.parse_key("robot/r1/state"), "not a cell key"),
        (lambda: p.parse_key("cell/lab/robot/r1/torque"), "not in the cell key tree"),
        (lambda: p.DeviceId.parse("r1"), "must be written <kind>/<id>"),
    ],
)
def test_bad_keys_say_what_is_wrong(build, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build()


def test_device_id_prints_and_parses() -> None:
    assert str(R1) == "robot/r1"
    assert p.DeviceId.parse("robot/r1") == R1
    assert p.describe_source("cell/lab/robot/r1/cmd/move_l") == "robot/r1 cmd/move_l"
    assert p.describe_source("cell/lab/estop") == "cell/lab/estop"


# -- wire format ------------------------------------------------------------------------


@pytest.mark.parametrize("message", _examples(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message: p.Message) -> None:
    payload = p.encode(message)
    assert payload[:4] == struct.pack("<2sBB", b"cj", *p.PROTOCOL_VERSION)
    assert p.decode(payload, type(message)) == message


@given(
    st.integers(0, 2**63 - 1),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=3, max_size=3),
)
def test_floats_survive_the_wire_bit_for_bit(seq: int, t_s: float, xyz: list[float]) -> None:
    sample = p.TrackerSample(
        seq=seq, t_s=t_s, target="smr", mode="3dof", status="ok", position_m=tuple(xyz)
    )
    back = p.decode(p.encode(sample), p.TrackerSample)
    assert back.t_s == t_s
    assert back.position_m == tuple(xyz)


def _with_version(message: p.Message, major: int, minor: int) -> bytes:
    return struct.pack("<2sBB", b"cj", major, minor) + p.encode(message)[4:]


def test_another_major_version_is_refused_naming_both_sides() -> None:
    state = _examples()[4]
    payload = _with_version(state, p.PROTOCOL_VERSION[0] + 1, 0)
    with pytest.raises(p.ProtocolVersionError) as info:
        p.decode(payload, p.RobotState, key="cell/lab/robot/r1/state", reader="controller")
    text = str(info.value)
    ours = "{}.{}".format(*p.PROTOCOL_VERSION)
    assert text.startswith(f"robot/r1 speaks protocol 2.0, this controller speaks {ours}")
    assert "upgrade controller" in text
    assert info.value.sender_version == (2, 0)
    older = _with_version(state, 0, 9)
    with pytest.raises(p.ProtocolVersionError, match="upgrade robot/r1"):
        p.decode(older, p.RobotState, key="cell/lab/robot/r1/state", reader="controller")


def test_a_newer_minor_version_with_an_added_field_still_decodes() -> None:
    body = b'{"active": true, "source": "plc/p1", "added_in_1_1": 42}'
    payload = struct.pack("<2sBB", b"cj", p.PROTOCOL_VERSION[0], 9) + body
    assert p.decode(payload, p.EStop) == p.EStop(active=True, source="plc/p1")


def test_a_move_of_protocol_1_2_with_speed_m_s_still_decodes() -> None:
    body = b'{"T_base_flange": {"position_m": [1.0, 0.0, 1.0]}, "speed_m_s": 0.05}'
    move = p.decode(struct.pack("<2sBB", b"cj", 1, 2) + body, p.MoveRequest)
    assert move.speed_mps == 0.05
    assert b'"speed_mps":0.05' in p.encode(move)
    assert b"speed_m_s" not in p.encode(move)


def test_foreign_and_invalid_payloads_are_refused_with_the_key() -> None:
    with pytest.raises(p.DecodeError, match="not a cell protocol message"):
        p.decode(b'{"active": true}', p.EStop, key="cell/lab/estop")
    with pytest.raises(p.DecodeError, match="encoding b'cm'"):
        p.decode(b"cm\x01\x00\x80", p.EStop)
    with pytest.raises(p.DecodeError, match=r"robot/r1 sent .* not a valid RobotState"):
        p.decode(p.encode(p.Ack()), p.RobotState, key="cell/lab/robot/r1/state")
    with pytest.raises(p.DecodeError, match="position_m"):
        p.decode(b"cj\x01\x00" + b'{"position_m": [1, 2], "quat_wxyz": [1, 0, 0, 0]}', PoseModel)


def test_the_real_time_messages_refuse_what_no_cell_can_mean() -> None:
    """Protocol 1.5: every value of the path and the loop is bounded, as 1.4's are."""
    import json

    move = _examples()[-4]
    assert isinstance(move, p.MovePath)
    header = p.encode(move)[: p.HEADER_SIZE]

    def with_value(path: tuple[object, ...], value: object) -> bytes:
        data = json.loads(p.encode(move)[p.HEADER_SIZE :])
        target = data
        for step in path[:-1]:
            target = target[step]
        target[path[-1]] = value
        return header + json.dumps(data).encode()

    assert p.decode(with_value(("speed_mps",), 0.5), p.MovePath).speed_mps == 0.5
    for path, value in (
        (("speed_mps",), 1e308),
        (("path", "segments", 1, "sweep_rad"), 1e308),
        (("path", "segments", 0, "start_m", 0), 1e308),
        (("path", "segments", 1, "normal", 2), -1e308),
        (("lease",), "x" * 100),
    ):
        with pytest.raises(p.DecodeError):
            p.decode(with_value(path, value), p.MovePath)
    with pytest.raises(ValueError, match="less than or equal"):
        p.RealtimeState(seq=0, t_s=0.0, state="active", correction_m=(2.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        p.RealtimeStart.model_validate(
            {
                "config": {"dead_band_m": float("inf")},
                "T_world_base": {"position_m": (0.0, 0.0, 0.0)},
                "T_flange_target": {"position_m": (0.0, 0.0, 0.0)},
            }
        )
    with pytest.raises(ValueError, match="at most 8"):
        p.RealtimeSummary.model_validate(
            {
                **_examples()[-1].model_dump(),
                "period_s": {f"p{i}": 0.004 for i in range(9)},
            }
        )


def test_non_finite_values_are_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        p.EStop(active=True, source="x", t_s=float("inf"))


def test_controller_events_decode_to_their_type() -> None:
    pose = PoseModel(position_m=(1.0, 2.0, 3.0))
    events = [
        p.TaskStarted(t_s=0.0, run_id="r", task_id="t1", task_kind="adjust"),
        p.TaskFinished(t_s=1.0, run_id="r", task_id="t1", duration_s=1.0),
        p.TaskFailed(t_s=1.0, run_id="r", task_id="t1", code="diverged", reason="ε_p grew"),
        p.CompensationIteration(
            t_s=0.5,
            run_id="r",
            task_id="t1",
            point="capto",
            iteration=2,
            B=pose,
            L=pose,
            R=pose,
            S=pose,
            V=pose,
            eps_p_m=3e-5,
            eps_r_rad=1e-4,
            within_tolerance=True,
        ),
        p.DeviceFault(t_s=2.0, device="tracker/t1", code="beam_broken", reason="beam broken"),
    ]
    for event in events:
        assert p.decode(p.encode(event), p.ControllerEvent).root == event


def test_deadline_attachment_round_trips() -> None:
    assert p.decode_deadline(p.encode_deadline(2.5)) == 2.5
    assert p.decode_deadline(None) is None
    assert p.decode_deadline(b"abc") is None


# -- messages ---------------------------------------------------------------------------


def test_tracker_sample_reading_must_match_its_status() -> None:
    with pytest.raises(ValueError, match="needs T_world_reflector"):
        p.TrackerSample(seq=0, t_s=0.0, target="r", mode="6dof", status="ok")
    with pytest.raises(ValueError, match="needs position_m"):
        p.TrackerSample(seq=0, t_s=0.0, target="r", mode="3dof", status="ok")
    with pytest.raises(ValueError, match="carries no reading"):
        p.TrackerSample(
            seq=0, t_s=0.0, target="r", mode="3dof", status="stopped", position_m=(0.0, 0.0, 0.0)
        )


def test_measure_takes_samples_or_a_window() -> None:
    with pytest.raises(ValueError, match="exactly one of samples or window_s"):
        p.TrackerMeasure()
    with pytest.raises(ValueError, match="exactly one of samples or window_s"):
        p.TrackerMeasure(samples=3, window_s=0.5)


def _markley_mean_wxyz(quats: np.ndarray) -> np.ndarray:
    """Oracle: eigenvector of Σ q·qᵀ with the largest eigenvalue (Markley et al. 2007)."""
    _, vectors = np.linalg.eigh(quats.T @ quats)
    q = vectors[:, -1]
    return q if q[0] >= 0 else -q


def test_measurement_is_the_proper_mean_of_the_ok_samples() -> None:
    rng = np.random.default_rng(0)
    center = Pose.from_euler_zyx([2.0, -1.0, 0.5], 0.3, -0.2, 0.1)
    samples, quats, positions = [], [], []
    for i in range(40):
        noise = Pose.from_rotvec(rng.normal(scale=2e-5, size=3), rng.normal(scale=3e-4, size=3))
        pose = center @ noise
        quats.append(pr.check_quaternion(pose.quat))
        positions.append(pose.position)
        samples.append(
            p.TrackerSample(
                seq=i,
                t_s=0.01 * i,
                target="refl",
                mode="6dof",
                status="ok",
                T_world_reflector=PoseModel.from_pose(pose),
            )
        )
    samples.insert(
        5, p.TrackerSample(seq=99, t_s=0.05, target="refl", mode="6dof", status="beam_broken")
    )
    measurement = p.TrackerMeasurement.from_samples(samples)
    assert measurement.n == 40
    assert measurement.n_rejected == 1
    assert measurement.status == "ok"
    assert (measurement.t_first_s, measurement.t_last_s) == (0.0, 0.39)
    mean = measurement.pose()
    positions_arr = np.array(positions)
    assert_allclose(mean.position, positions_arr.mean(axis=0), atol=1e-12)
    q_mean = _markley_mean_wxyz(np.array(quats))
    assert_allclose(mean.quat, q_mean, atol=1e-9)
    spread = np.sqrt(np.sum((positions_arr - positions_arr.mean(axis=0)) ** 2) / 39)
    assert measurement.std_position_m == pytest.approx(spread, rel=1e-9)
    angles = [
        pr.quaternion_dist(pr.check_quaternion(q), pr.check_quaternion(q_mean)) for q in quats
    ]
    assert measurement.std_rotation_rad == pytest.approx(
        np.sqrt(np.sum(np.square(angles)) / 39), rel=1e-6
    )


def test_measurement_in_3dof_and_with_no_ok_sample() -> None:
    points = [(1.0, 2.0, 3.0), (1.0, 2.0, 3.002)]
    samples = [
        p.TrackerSample(seq=i, t_s=float(i), target="smr", mode="3dof", status="ok", position_m=xyz)
        for i, xyz in enumerate(points)
    ]
    measurement = p.TrackerMeasurement.from_samples(samples)
    assert measurement.T_world_reflector is None
    assert_allclose(measurement.position_m, (1.0, 2.0, 3.001))
    assert measurement.std_position_m == pytest.approx(np.sqrt(2 * 0.001**2))
    with pytest.raises(ValueError, match="has no pose"):
        measurement.pose()
    broken = [p.TrackerSample(seq=0, t_s=0.0, target="smr", mode="3dof", status="out_of_range")]
    failed = p.TrackerMeasurement.from_samples(broken)
    assert (failed.status, failed.n, failed.n_rejected) == ("out_of_range", 0, 1)
    with pytest.raises(ValueError, match="mix targets"):
        p.TrackerMeasurement.from_samples([*samples, broken[0].model_copy(update={"target": "x"})])


def test_every_command_and_stream_has_message_models() -> None:
    for (kind, verb), spec in p.COMMANDS.items():
        assert kind in p.DEVICE_KINDS
        assert (spec.kind, spec.verb) == (kind, verb)
        assert issubclass(spec.request, p.Message)
        assert issubclass(spec.reply, p.Message)
    assert set(p.STATE_MODELS) == set(p.DEVICE_KINDS)
    for request, reply in p.SIM_COMMANDS.values():
        assert issubclass(request, p.Message)
        assert issubclass(reply, p.Message)
    with pytest.raises(KeyError, match=r"robot has no command 'fly'.*move_l"):
        p.command("robot", "fly")


def test_process_image_bus_health() -> None:
    image = p.ProcessImage(
        seq=0, t_s=0.0, slaves={"a": "OP"}, working_counter=3, expected_working_counter=3
    )
    assert image.bus_ok
    assert not image.model_copy(update={"working_counter": 2}).bus_ok
    assert not image.model_copy(update={"slaves": {"a": "SAFEOP"}}).bus_ok


def test_run_and_process_events_decode_to_their_type() -> None:
    pose = PoseModel(position_m=(5.2, 0.0, -1.2), quat_wxyz=(0.0, 0.0, 0.0, 1.0))
    events = [
        p.RunStarted(
            t_s=0.0,
            run_id="r",
            cell_id="lab",
            task_file="tasks/hexapod.xml",
            tasks=(p.RunTask(id="adjust-hexapod", kind="adjust", subject="hexapod-1"),),
            T_world_base=pose,
            T_flange_reflector=pose,
        ),
        p.PoseSaved(
            t_s=1.0,
            run_id="r",
            task_id="probe-hexapod",
            kind="location",
            name="hexapod-1.as-found",
            subject="hexapod-1",
            pose=pose,
            residual_position_m=4e-6,
        ),
        p.DeviationSample(t_s=2.0, run_id="r", task_id="d", point="bushing", B=pose, L=pose),
        p.HoleDrilled(
            t_s=3.0,
            run_id="r",
            task_id="d",
            frame="frame-1",
            hole="h1",
            planned_m=(0.05, 0.04, 0.0),
            measured_m=(0.05003, 0.03996, 0.0),
        ),
        p.RunFinished(t_s=4.0, run_id="r", status="failed", reason="interlock"),
    ]
    for event in events:
        assert p.decode_controller_event(p.encode(event)) == event
        assert p.decode(p.encode(event), p.ControllerEvent).root == event
    assert events[3].error_m == pytest.approx(5e-5)


def test_an_unknown_controller_event_decodes_as_unknown() -> None:
    header = struct.pack("<2sBB", b"cj", *p.PROTOCOL_VERSION)
    body = b'{"event": "spindle_torque", "t_s": 3.5, "torque_nm": 1.2}'
    event = p.decode_controller_event(header + body, key="cell/lab/controller/event")
    assert event == p.UnknownEvent(event="spindle_torque", t_s=3.5, body=body.decode())


def test_a_known_controller_event_that_does_not_validate_still_raises() -> None:
    header = struct.pack("<2sBB", b"cj", *p.PROTOCOL_VERSION)
    with pytest.raises(p.DecodeError, match="run_id"):
        p.decode_controller_event(header + b'{"event": "task_started", "t_s": 1.0}')
    with pytest.raises(p.DecodeError, match="not JSON"):
        p.decode_controller_event(header + b"{oops")
    with pytest.raises(p.ProtocolVersionError):
        p.decode_controller_event(struct.pack("<2sBB", b"cj", 9, 0) + b"{}")


def test_a_dashboard_holds_a_liveliness_token_of_its_own_kind() -> None:
    keys = p.Keys("lab")
    token = keys.alive(p.DeviceId("dashboard", "ops-1"))
    assert token == "cell/lab/alive/dashboard/ops-1"
    assert p.parse_key(token).device == p.DeviceId("dashboard", "ops-1")
    with pytest.raises(ValueError, match="unknown device kind"):
        keys.state(p.DeviceId("dashboard", "ops-1"))
