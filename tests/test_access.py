"""Who may do what on the bus: the grants from the key tree, the router's ACL, the shipped files."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import pytest
import zenoh

from cell import bus as cb
from cell.bus.acl import MESSAGES, access_control
from cell.celldesc import CellDescription, ModuleSpec, cell_devices, load_cell
from cell.deployment import router_config
from cell.protocol import COMMANDS, SIM_COMMANDS, DeviceId, Keys
from cell.protocol.access import (
    CONTROLLER,
    DASHBOARD,
    SIM_SERVERS,
    Action,
    Grant,
    grants,
    identities,
    identity,
)

CELL = load_cell()
DEVICES = cell_devices(CELL)
KEYS = Keys(CELL.id)
SAMPLE_ARGS = {
    "device": DeviceId("robot", "r1"),
    "verb": "move_l",
    "kind": "robot",
    "body": "flange",
}


def _includes(expression: str, key: str) -> bool:
    return zenoh.KeyExpr(expression).includes(zenoh.KeyExpr(key))


def _who(action: Action, key: str, simulation: bool = False) -> set[str]:
    """The identities that may ``action`` on the concrete ``key``."""
    return {
        g.identity
        for g in grants(CELL.id, DEVICES, simulation=simulation)
        if g.action == action and _includes(g.key, key)
    }


def _key_methods() -> list[str]:
    return [
        name
        for name, member in inspect.getmembers(Keys, inspect.isfunction)
        if not name.startswith("_")
    ]


def test_every_key_of_the_tree_has_a_writer_or_is_a_pattern_to_read() -> None:
    """A key family added to `Keys` without a grant fails here (or is listed as read-only)."""
    read_patterns = {"alive_all", "alive_kind", "states", "events", "sim_states", "sim_bodies",
                     "sim_alive_all", "sim_all", "heartbeats", "realtimes"}  # fmt: skip
    sim_grants = grants(CELL.id, DEVICES, simulation=True)
    for name in _key_methods():
        method = getattr(KEYS, name)
        params = [p for p in inspect.signature(method).parameters if p != "self"]
        args = {**SAMPLE_ARGS, "verb": "reset"} if name == "sim_cmd" else SAMPLE_ARGS
        key = method(*(args[p] for p in params))
        if name in read_patterns:
            continue
        writers = [g for g in sim_grants if _includes(g.key, key) and g.action != Action.QUERY]
        assert writers, f"Keys.{name}() -> {key} has nobody allowed to write or serve it"


def test_only_the_controller_queries_device_commands() -> None:
    for kind, verb in COMMANDS:
        device = next(d for d in DEVICES if d.kind == kind)
        key = KEYS.cmd(device, verb)
        assert _who(Action.QUERY, key) == {CONTROLLER}, key
        assert _who(Action.SERVE, key) == {identity(device)}, key


def test_only_the_plc_publishes_the_estop_and_each_device_its_own_keys() -> None:
    assert _who(Action.PUBLISH, KEYS.estop()) == {"plc-p1"}
    for device in DEVICES:
        assert _who(Action.PUBLISH, KEYS.state(device)) == {identity(device)}
        assert _who(Action.PUBLISH, KEYS.event(device)) == {identity(device)}
        assert _who(Action.TOKEN, KEYS.alive(device)) == {identity(device)}
    robot = DeviceId("robot", "r1")
    assert _who(Action.PUBLISH, KEYS.realtime(robot)) == {"robot-r1"}  # its loop's state
    tracker = DeviceId("tracker", "t1")
    assert _who(Action.SERVE, KEYS.cmd(tracker, "measure")) == {"tracker-t1"}
    assert _who(Action.TOKEN, KEYS.alive(DeviceId("controller", "main"))) == {CONTROLLER}
    assert _who(Action.TOKEN, KEYS.alive(DeviceId("dashboard", "ops"))) == {DASHBOARD}


def test_the_dashboard_only_reads_and_holds_its_token() -> None:
    mine = [g for g in grants(CELL.id, DEVICES, simulation=True) if g.identity == DASHBOARD]
    assert mine == [Grant(DASHBOARD, Action.TOKEN, KEYS.alive_kind("dashboard"))]


def test_nobody_writes_sim_keys_outside_simulation() -> None:
    plant = grants(CELL.id, DEVICES, simulation=False)
    assert not [g for g in plant if _includes(KEYS.sim_all(), g.key)]
    simulated = grants(CELL.id, DEVICES, simulation=True)
    assert {g.key for g in simulated if g.simulation} <= {
        k for k in (g.key for g in simulated) if _includes(KEYS.sim_all(), k)
    }
    for verb in SIM_COMMANDS:
        servers = _who(Action.SERVE, KEYS.sim_cmd(verb), simulation=True)
        kinds = {name.partition("-")[0] for name in servers}
        assert kinds == set(SIM_SERVERS[verb]), verb
        assert _who(Action.QUERY, KEYS.sim_cmd(verb), simulation=True) == {CONTROLLER}


def test_a_new_device_gets_its_grants() -> None:
    bigger = CELL.model_copy(
        update={"modules": [*CELL.modules, ModuleSpec(id="tripod-9", kind="pogo")]}
    )
    devices = cell_devices(bigger)
    assert "module-tripod-9" in identities(devices)
    tripod = DeviceId("module", "tripod-9")
    names = {g.identity for g in grants(bigger.id, devices, simulation=False)}
    assert "module-tripod-9" in names
    block = access_control(bigger.id, grants(bigger.id, devices, simulation=False))
    policy = next(p for p in block["policies"] if p["id"] == "module-tripod-9")
    rules = {r["id"]: r for r in block["rules"]}
    keys = [k for r in policy["rules"] for k in rules[r]["key_exprs"]]
    assert Keys(bigger.id).state(tripod) in keys
    assert Keys(bigger.id).alive(tripod) in keys


def test_the_acl_denies_by_default_and_lists_one_subject_per_identity() -> None:
    block = access_control(CELL.id, grants(CELL.id, DEVICES, simulation=False))
    assert block["enabled"] is True
    assert block["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in block["subjects"]}
    assert subjects == {name: [name] for name in identities(DEVICES) if name != "router"}
    rules = {r["id"]: r for r in block["rules"]}
    assert all(r["permission"] == "allow" for r in rules.values())
    for policy in block["policies"]:
        for rule_id in policy["rules"]:
            assert rule_id in rules, rule_id
    tracker = next(p for p in block["policies"] if p["id"] == "tracker-t1")
    serve = rules["tracker-t1 serve"]
    assert serve["messages"] == list(MESSAGES[Action.SERVE])
    assert serve["flows"] == ["ingress"]
    assert KEYS.cmd(DeviceId("tracker", "t1"), "measure") in serve["key_exprs"]
    assert "tracker-t1 serve" in tracker["rules"]


def _config_json(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


def _set(value: object) -> object:
    """Without zenoh's unset (None) fields."""
    if isinstance(value, dict):
        return {k: _set(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_set(v) for v in value]
    return value


def test_the_shipped_router_config_is_secure_and_its_acl_is_the_generated_one() -> None:
    config = zenoh.Config.from_file(str(cb.deploy_config("router")))
    assert _config_json(config, "listen/endpoints") == ["tls/0.0.0.0:7447"]
    tls = _config_json(config, "transport/link/tls")
    assert tls["enable_mtls"] is True
    assert tls["listen_certificate"] == "/etc/cell/keys/router.pem"
    assert _config_json(config, "adminspace/permissions") == {"read": True, "write": False}
    shipped = _set(_config_json(config, "access_control"))
    block = access_control(CELL.id, grants(CELL.id, DEVICES, simulation=False))
    generated = json.loads(json.dumps(block))
    assert shipped == generated, (
        "deploy/router.json5's access_control differs from the generated one: replace it "
        "with the output of `cell keys acl`"
    )


@pytest.mark.parametrize("role", ["controller", "dashboard", "tracker", "robot", "plc", "module"])
def test_the_shipped_client_configs_use_mutual_tls(role: str) -> None:
    config = zenoh.Config.from_file(str(cb.deploy_config(role)))
    assert _config_json(config, "connect/endpoints") == ["tls/localhost:7447"]
    assert _config_json(config, "transport/link/tls/enable_mtls") is True


# -- the transport policy of cell.bus ---------------------------------------------------


@pytest.mark.parametrize(
    "endpoints",
    [
        {"connect": ["tcp/10.0.0.5:7447"]},
        {"listen": ["tcp/0.0.0.0:7447"]},
        {"listen": ["udp/192.168.1.2:7447"]},
        {"connect": ["tcp/[::]:7447"]},
    ],
)
def test_plain_tcp_beyond_loopback_is_refused(endpoints: dict[str, list[str]]) -> None:
    with pytest.raises(cb.BusConfigError, match=r"no TLS beyond this host.*cell keys init"):
        cb.make_config(mode="client", **endpoints)


def test_plain_tcp_on_loopback_is_accepted_and_a_peer_listens_nowhere_by_default() -> None:
    config = cb.make_config(connect=["tcp/127.0.0.1:7447", "tcp/localhost:1", "tcp/[::1]:2"])
    assert _config_json(config, "listen/endpoints") == []
    assert cb.transport_summary(config).startswith("plain TCP on loopback")
    with pytest.raises(cb.BusConfigError, match="no TLS beyond this host"):
        cb.make_config(mode="router")  # zenoh's default: every interface, plain


def test_a_tls_endpoint_without_keys_says_how_to_make_them(tmp_path: Path) -> None:
    with pytest.raises(cb.BusConfigError, match=r"no TLS keys for 'robot-r1' in .*cell keys init"):
        cb.make_config(connect=["tls/10.0.0.5:7447"], keys=tmp_path, identity="robot-r1")
    with pytest.raises(cb.BusConfigError, match=r"/etc/cell/keys/ca.pem: no such file.*keys init"):
        cb.make_config(cb.deploy_config("robot"))


def test_keys_and_identity_fill_the_tls_files(tmp_path: Path) -> None:
    for name in ("ca.pem", "robot-r1.pem", "robot-r1.key"):
        (tmp_path / name).write_text("x")
    config = cb.make_config(
        cb.deploy_config("robot"), connect=["tls/10.0.0.5:7447"], keys=tmp_path, identity="robot-r1"
    )
    tls = _config_json(config, "transport/link/tls")
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert tls["connect_certificate"] == str(tmp_path / "robot-r1.pem")
    assert tls["connect_private_key"] == str(tmp_path / "robot-r1.key")
    assert tls["enable_mtls"] is True
    assert cb.transport_summary(config) == "mutual TLS as robot-r1"


def test_a_plain_router_on_loopback_runs_without_access_control() -> None:
    built = router_config(CELL, cb.BusOptions(listen=("tcp/127.0.0.1:7447",)))
    assert built.secure is False
    assert _config_json(built.config, "access_control/enabled") is False
    assert "no TLS and no access control" in built.notes[0]
    assert _config_json(built.config, "adminspace/enabled") is True


def test_a_cell_description_of_json_loads_like_toml(tmp_path: Path) -> None:
    file = tmp_path / "cell.json"
    file.write_text(json.dumps(CELL.model_dump(mode="json", by_alias=True)))
    assert load_cell(file) == CELL
    assert isinstance(load_cell(file), CellDescription)


@pytest.mark.parametrize("listen", ["tcp/0.0.0.0:7447", "tcp/10.0.0.5:7447", "tls/127.0.0.1:7447"])
def test_the_simulated_cell_without_keys_stays_on_loopback_tcp(listen: str) -> None:
    from cell.launcher import SimCell, SimCellError

    with pytest.raises(SimCellError, match=r"only with TLS|stays on loopback"):
        SimCell(CELL, listen=listen)


def test_the_simulated_cell_with_keys_listens_on_tls_only(tmp_path: Path) -> None:
    from cell.certificates import issue
    from cell.launcher import SimCell, SimCellError

    with pytest.raises(SimCellError, match=r"no TLS keys for 'router'"):
        SimCell(CELL, listen="tls/127.0.0.1:7447", keys=tmp_path)
    issue(tmp_path, CELL.id, identities(DEVICES))
    with pytest.raises(SimCellError, match="listens on tls/"):
        SimCell(CELL, listen="tcp/127.0.0.1:7447", keys=tmp_path)
    sim = SimCell(CELL, listen="tls/0.0.0.0:7447", keys=tmp_path)
    assert sim.endpoint == "tls/localhost:7447"
    assert "mutual TLS" in sim.transport
