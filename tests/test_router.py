"""`cell router` as a process, and sessions over TLS with generated certificates."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell import bus as cb
from cell import protocol as p
from cell.pose_model import PoseModel

ROOT = Path(__file__).resolve().parents[1]
R1 = p.DeviceId("robot", "r1")
PLAIN = {"multicast_scouting": False, "lease_s": 1.0}


def _start_router(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "cell", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def test_cell_router_carries_traffic_and_stops_on_sigterm() -> None:
    endpoint = cb.free_endpoint()
    router = _start_router("--listen", endpoint)
    try:
        assert router.stdout is not None
        banner = router.stdout.readline()
        assert f"listening on {endpoint}" in banner, banner
        assert "router.json5" in banner  # the shipped config, found from any directory
        config = cb.deploy_config("robot")
        with (
            cb.open_session(config, name="robot/r1", connect=[endpoint], **PLAIN) as agent,
            cb.open_session(
                cb.deploy_config("controller"), name="controller", connect=[endpoint], **PLAIN
            ) as ctl,
        ):
            agent.declare_alive(R1)
            agent.serve_command(R1, "stop", lambda request, context: p.Ack(detail="stopped"))
            ctl.wait_for(R1, 10.0)
            assert ctl.call(R1, "stop", p.Empty(), 5.0) == p.Ack(detail="stopped")
        router.send_signal(signal.SIGTERM)
        out, err = router.communicate(timeout=20)
        assert router.returncode == 0, err
        assert "cell router stopped" in out
    finally:
        router.kill()
        router.wait(10)


def test_cell_router_drops_a_message_above_its_cap_and_keeps_the_senders_link() -> None:
    """The shipped router takes at most 1 MiB of payload plus zenoh's headers
    (`transport/link/rx/max_message_size`): a larger message goes no further, and the
    sender's next message does."""
    from cell.bus.drops import MAX_PAYLOAD_BYTES

    endpoint = cb.free_endpoint()
    router = _start_router("--listen", endpoint)
    try:
        assert router.stdout is not None
        assert f"listening on {endpoint}" in router.stdout.readline()
        key = "cell/lab/robot/r1/event"
        got: list[int] = []
        with (
            cb.open_session(
                cb.deploy_config("robot"), name="robot/r1", connect=[endpoint], **PLAIN
            ) as sender,
            cb.open_session(
                cb.deploy_config("controller"), name="controller", connect=[endpoint], **PLAIN
            ) as reader,
        ):
            subscriber = reader.session.declare_subscriber(
                key, lambda sample: got.append(len(sample.payload.to_bytes()))
            )
            deadline = time.monotonic() + 10.0
            while not got and time.monotonic() < deadline:  # until the route stands
                sender.session.put(key, b"ready")
                time.sleep(0.05)
            assert got, "no route through the router"
            got.clear()
            sender.session.put(key, b"x" * (2 * MAX_PAYLOAD_BYTES))
            sender.session.put(key, b"x" * (MAX_PAYLOAD_BYTES // 2))
            deadline = time.monotonic() + 10.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)
            subscriber.undeclare()
        assert got == [MAX_PAYLOAD_BYTES // 2]  # the oversized one never arrived
    finally:
        router.kill()
        router.wait(10)


def test_cell_router_reports_a_bad_config(tmp_path: Path) -> None:
    bad = tmp_path / "router.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: 7 } }")
    router = _start_router("--config", str(bad))
    _, err = router.communicate(timeout=30)
    assert router.returncode == 1
    assert f"cell router: {bad}: not a valid zenoh config" in err


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture
def certificates(tmp_path: Path) -> Path:
    """A CA, and one certificate for localhost signed by it (router and clients share it)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    _openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=cell-ca",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        cwd=tmp_path,
    )
    _openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        "/CN=localhost",
        "-keyout",
        "node.key",
        "-out",
        "node.csr",
        cwd=tmp_path,
    )
    (tmp_path / "san.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    _openssl(
        "x509",
        "-req",
        "-in",
        "node.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        "san.ext",
        "-out",
        "node.pem",
        cwd=tmp_path,
    )
    return tmp_path


def test_mutual_tls_through_a_router(certificates: Path) -> None:
    endpoint = cb.free_endpoint("localhost").replace("tcp/", "tls/")
    tls = cb.Tls(
        root_ca_certificate=certificates / "ca.pem",
        certificate=certificates / "node.pem",
        private_key=certificates / "node.key",
        mutual=True,
    )
    state = p.RobotState(
        seq=1,
        t_s=0.0,
        T_base_flange=PoseModel(position_m=(1.0, 0.0, 1.0)),
        joints_rad=(0.0,) * 6,
        moving=False,
        settled=True,
    )
    with (
        cb.open_session(name="router", mode="router", listen=[endpoint], tls=tls, **PLAIN),
        cb.open_session(name="robot/r1", mode="client", connect=[endpoint], tls=tls, **PLAIN) as a,
        cb.open_session(
            name="controller", mode="client", connect=[endpoint], tls=tls, **PLAIN
        ) as c,
    ):
        a.declare_alive(R1)
        c.wait_for(R1, 10.0)
        latest = c.latest(c.keys.state(R1), p.RobotState)
        publisher = a.publisher(a.keys.state(R1))
        deadline = time.monotonic() + 10.0
        while not publisher.matched:
            assert time.monotonic() < deadline, "the subscription never reached the publisher"
            time.sleep(0.01)
        publisher.put(state)
        assert latest.wait_newer(None, 5.0) == state


def test_a_client_without_the_ca_cannot_join(certificates: Path) -> None:
    endpoint = cb.free_endpoint("localhost").replace("tcp/", "tls/")
    tls = cb.Tls(
        certificates / "ca.pem", certificates / "node.pem", certificates / "node.key", mutual=True
    )
    with cb.open_session(name="router", mode="router", listen=[endpoint], tls=tls, **PLAIN):
        no_certificate = cb.Tls(certificates / "ca.pem")  # presents no client certificate
        with pytest.raises(cb.BusConfigError, match="robot/r1: cannot open a zenoh session"):
            cb.open_session(
                name="robot/r1",
                mode="client",
                connect=[endpoint],
                tls=no_certificate,
                options={"connect/timeout_ms": 1000},
                **PLAIN,
            )


def test_user_password_authentication(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("robot:secret\ncontroller:other\n")
    endpoint = cb.free_endpoint()
    router_auth = cb.Auth(dictionary_file=users)
    with cb.open_session(
        name="router", mode="router", listen=[endpoint], auth=router_auth, **PLAIN
    ):
        with cb.open_session(
            name="robot/r1",
            mode="client",
            connect=[endpoint],
            auth=cb.Auth(user="robot", password="secret"),
            **PLAIN,
        ) as agent:
            agent.declare_alive(R1)
        with pytest.raises(cb.BusConfigError, match="wrong password also shows as a timeout"):
            cb.open_session(
                name="robot/r1",
                mode="client",
                connect=[endpoint],
                auth=cb.Auth(user="robot", password="guess"),
                options={"connect/timeout_ms": 1000},
                **PLAIN,
            )
