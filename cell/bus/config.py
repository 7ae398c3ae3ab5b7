"""Zenoh configuration and opening a session: a JSON5 file plus overrides, TLS, user/password.

Secure by default: a session may use plain TCP (or UDP, WebSocket) only on loopback, where
every process belongs to this host. Any other endpoint must be ``tls/`` (or ``quic/``),
with mutual TLS: each side presents the certificate of its identity, found in a keys
directory made by ``cell keys init`` (`keys` and `identity`), or given file by file
(`Tls`). Missing keys fail with a message that says how to make them, never a silent
fall-back to plain TCP.
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import zenoh

from cell.bus.errors import BusConfigError
from cell.bus.session import Bus

__all__ = [
    "DEFAULT_KEYS_DIR",
    "DEPLOY_ROLES",
    "Auth",
    "BusOptions",
    "KeyFiles",
    "Tls",
    "check_keys",
    "default_keys_dir",
    "deploy_config",
    "endpoints_of",
    "free_endpoint",
    "is_loopback",
    "is_secure",
    "key_files",
    "make_config",
    "open_session",
    "transport_summary",
]

DEFAULT_KEYS_DIR = Path("/etc/cell/keys")
"""Where a host keeps the cell's CA and its identities' keys (``CELL_KEYS`` overrides it)."""
SECURE_PROTOCOLS = ("tls", "quic")
LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")


@dataclass(frozen=True)
class Tls:
    """TLS files (``transport/link/tls``); ``mutual`` turns on mTLS on this side.

    The certificate and key serve both for listening and for connecting; with
    ``mutual`` the connecting side presents them too (zenoh's ``enable_mtls``),
    without which it presents no certificate.
    """

    root_ca_certificate: Path
    certificate: Path | None = None
    private_key: Path | None = None
    mutual: bool = False


@dataclass(frozen=True)
class Auth:
    """User/password authentication (``transport/auth/usrpwd``).

    A connecting side gives ``user`` and ``password``; a router checks them
    against ``dictionary_file`` (lines of ``user:password``). A wrong password
    makes `open_session` time out rather than say so (zenoh 1.10).
    """

    user: str | None = None
    password: str | None = None
    dictionary_file: Path | None = None


@dataclass(frozen=True)
class KeyFiles:
    """The files one identity needs: the cell's CA, its certificate and its private key."""

    ca: Path
    certificate: Path
    private_key: Path


def default_keys_dir() -> Path:
    """``$CELL_KEYS``, or `DEFAULT_KEYS_DIR`."""
    return Path(os.environ.get("CELL_KEYS") or DEFAULT_KEYS_DIR)


def key_files(directory: Path, identity: str) -> KeyFiles:
    """Where ``cell keys init`` puts ``identity``'s files in ``directory``."""
    return KeyFiles(
        directory / "ca.pem", directory / f"{identity}.pem", directory / f"{identity}.key"
    )


def check_keys(directory: Path, identity: str) -> KeyFiles:
    """``identity``'s files in ``directory``; `BusConfigError` says which are missing and why."""
    files = key_files(directory, identity)
    missing = [p.name for p in (files.ca, files.certificate, files.private_key) if not p.is_file()]
    if missing:
        raise BusConfigError(
            f"no TLS keys for {identity!r} in {directory} ({', '.join(missing)} missing): "
            "a cell's bus uses mutual TLS beyond loopback. Create the cell's keys once with "
            "`cell keys init --out DIR`, copy ca.pem and this identity's "
            f"{identity}.pem and {identity}.key to this host, and pass --keys DIR (or put "
            f"them in {DEFAULT_KEYS_DIR}); see docs/deploy.md. A `cell sim` on this host "
            "needs no keys: --connect tcp/127.0.0.1:7447"
        )
    return files


@dataclass(frozen=True)
class BusOptions:
    """Where a process reaches the bus and how it proves who it is: the commands' bus options.

    ``keys`` is a directory from ``cell keys init`` (default `default_keys_dir`, used only
    for TLS endpoints) and ``identity`` the name of this process's certificate in it
    (``controller``, ``tracker-t1``; each command knows its own). ``tls`` gives the files
    one by one instead.
    """

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config: Path | None = None
    keys: Path | None = None
    identity: str | None = None
    tls: Tls | None = None
    auth: Auth | None = None

    def session_args(self, identity: str) -> dict[str, Any]:
        """Keyword arguments of `open_session` / `make_config`; ``identity`` unless given."""
        return {
            "connect": list(self.connect) or None,
            "listen": list(self.listen) or None,
            "keys": self.keys,
            "identity": self.identity or identity,
            "tls": self.tls,
            "auth": self.auth,
        }


def _zenoh_message(exc: Exception) -> str:
    """The zenoh error without the Rust source location it appends."""
    text = str(exc)
    cut = text.rfind(" at /")
    return text[:cut] if cut > 0 else text


def _insert(config: zenoh.Config, key: str, value: Any, origin: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        message = f"{origin}: cannot set {key} = {value!r}: {_zenoh_message(exc)}"
        raise BusConfigError(message) from None


def _existing_file(path: Path | str, what: str) -> str:
    file = Path(path)
    if not file.is_file():
        raise BusConfigError(f"{what} {file}: no such file")
    return str(file)


def _split(endpoint: str) -> tuple[str, str]:
    """``tls/10.0.0.5:7447#iface=eth0`` → (``tls``, ``10.0.0.5``)."""
    protocol, _, address = str(endpoint).partition("/")
    address = address.split("?", 1)[0].split("#", 1)[0]
    host = address.rpartition(":")[0] if ":" in address else address
    return protocol, host.strip("[]")


def is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint`` stays on this host (127.0.0.0/8, ::1, localhost, a unix socket)."""
    protocol, host = _split(endpoint)
    if protocol in LOCAL_PROTOCOLS:
        return True
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_secure(endpoint: str) -> bool:
    """Whether ``endpoint`` is TLS (``tls/``, ``quic/``)."""
    return _split(endpoint)[0] in SECURE_PROTOCOLS


def endpoints_of(config: zenoh.Config) -> tuple[list[str], list[str]]:
    """The (listen, connect) endpoints ``config`` uses in its mode."""
    mode = json.loads(config.get_json("mode")) or "peer"
    out: list[list[str]] = []
    for key in ("listen/endpoints", "connect/endpoints"):
        value = json.loads(config.get_json(key)) or []
        if isinstance(value, dict):
            value = value.get(mode) or []
        out.append([str(e) for e in value])
    return out[0], out[1]


def transport_summary(config: zenoh.Config) -> str:
    """How ``config`` talks: ``mutual TLS as tracker-t1`` or plain TCP on loopback, for logs."""
    listen, connect = endpoints_of(config)
    if any(is_secure(e) for e in listen + connect):
        tls = json.loads(config.get_json("transport/link/tls"))
        cert = tls.get("connect_certificate") or tls.get("listen_certificate") or ""
        who = Path(cert).stem if cert else "no certificate"
        return f"mutual TLS as {who}" if tls.get("enable_mtls") else f"TLS as {who}"
    return "plain TCP on loopback: no TLS, no access control"


_ZENOH_DEFAULT_LISTEN = json.loads(zenoh.Config().get_json("listen/endpoints"))


def _check_transport(
    config: zenoh.Config,
    origin: str,
    keys: Path | None,
    identity: str | None,
    tls: Tls | None,
) -> Tls | None:
    """Refuse plain endpoints off loopback; the TLS files for TLS endpoints, or None."""
    listen, connect = endpoints_of(config)
    plain = [e for e in listen + connect if not is_secure(e) and not is_loopback(e)]
    if plain:
        where = ", ".join(plain)
        secure = ", ".join("tls/" + e.partition("/")[2] for e in plain)
        raise BusConfigError(
            f"{where}: no TLS beyond this host: a cell's bus uses mutual TLS off loopback. "
            f"Use {secure} with the cell's keys (`cell keys init`, then --keys DIR; see "
            "docs/deploy.md); plain tcp/ only on 127.0.0.1 or localhost"
        )
    if tls is not None or not any(is_secure(e) for e in listen + connect):
        return tls
    if identity is not None or keys is not None:
        if identity is None:
            raise BusConfigError(f"{origin}: --keys needs the identity to use in it (--role)")
        files = check_keys(keys or default_keys_dir(), identity)
        return Tls(files.ca, files.certificate, files.private_key, mutual=True)
    files_set = json.loads(config.get_json("transport/link/tls"))
    wanted = ["root_ca_certificate"]
    if listen:
        wanted += ["listen_certificate", "listen_private_key"]
    if connect and files_set.get("enable_mtls"):
        wanted += ["connect_certificate", "connect_private_key"]
    for name in wanted:
        value = files_set.get(name)
        if not value or not Path(value).is_file():
            raise BusConfigError(
                f"{origin}: transport/link/tls/{name} "
                + (f"{value}: no such file" if value else "is not set")
                + ": a TLS endpoint needs the cell's keys; create them with `cell keys "
                "init --out DIR` and pass --keys DIR (docs/deploy.md)"
            )
    return None


def make_config(
    config_file: str | Path | None = None,
    *,
    mode: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    lease_s: float | None = None,
    multicast_scouting: bool | None = None,
    tls: Tls | None = None,
    auth: Auth | None = None,
    keys: Path | None = None,
    identity: str | None = None,
    options: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh config from a standard JSON5 file (or zenoh's defaults) with overrides.

    ``listen`` and ``connect`` replace the file's endpoints. ``lease_s`` sets
    ``transport/link/tx/lease``: the lease this side announces, which is how
    long a frozen process takes to be noticed by everyone else, so each agent
    sets its own. ``options`` inserts any other zenoh key (``"a/b/c": value``).

    Plain endpoints off loopback raise `BusConfigError`. For TLS endpoints the
    certificate is ``tls``'s, or ``identity``'s in the keys directory ``keys``
    (default `default_keys_dir`), or the file's own; missing files raise, naming
    ``cell keys init``. A peer that is not told where to listen listens nowhere
    (zenoh's default is every interface).
    """
    if config_file is not None:
        file = _existing_file(config_file, "zenoh config")
        try:
            config = zenoh.Config.from_file(file)
        except zenoh.ZError as exc:
            message = f"{file}: not a valid zenoh config: {_zenoh_message(exc)}"
            raise BusConfigError(message) from None
        origin = file
    else:
        config, origin = zenoh.Config(), "zenoh config"
    if mode is not None:
        if mode not in ("peer", "client", "router"):
            raise BusConfigError(f"mode {mode!r} is not one of peer, client, router")
        _insert(config, "mode", mode, origin)
    if listen is not None:
        _insert(config, "listen/endpoints", list(listen), origin)
    if connect is not None:
        _insert(config, "connect/endpoints", list(connect), origin)
    if lease_s is not None:
        if not lease_s > 0:
            raise BusConfigError(f"lease_s must be positive, got {lease_s}")
        _insert(config, "transport/link/tx/lease", max(1, round(lease_s * 1000)), origin)
    if multicast_scouting is not None:
        _insert(config, "scouting/multicast/enabled", multicast_scouting, origin)
    if auth is not None:
        if auth.user is not None:
            _insert(config, "transport/auth/usrpwd/user", auth.user, origin)
        if auth.password is not None:
            _insert(config, "transport/auth/usrpwd/password", auth.password, origin)
        if auth.dictionary_file is not None:
            dictionary = _existing_file(auth.dictionary_file, "usrpwd dictionary")
            _insert(config, "transport/auth/usrpwd/dictionary_file", dictionary, origin)
    for key, value in (options or {}).items():
        _insert(config, key, value, origin)
    default_listen = json.loads(config.get_json("listen/endpoints")) == _ZENOH_DEFAULT_LISTEN
    if listen is None and default_listen and json.loads(config.get_json("mode")) in (None, "peer"):
        _insert(config, "listen/endpoints", [], origin)
    tls = _check_transport(config, origin, keys, identity, tls)
    if tls is not None:
        _insert_tls(config, tls, origin)
    return config


def _insert_tls(config: zenoh.Config, tls: Tls, origin: str) -> None:
    tls_config: dict[str, Any] = {
        "root_ca_certificate": _existing_file(tls.root_ca_certificate, "TLS root CA"),
        "enable_mtls": tls.mutual,
    }
    if tls.certificate is not None:
        cert = _existing_file(tls.certificate, "TLS certificate")
        tls_config["listen_certificate"] = tls_config["connect_certificate"] = cert
    if tls.private_key is not None:
        key = _existing_file(tls.private_key, "TLS private key")
        tls_config["listen_private_key"] = tls_config["connect_private_key"] = key
    for name, value in tls_config.items():
        _insert(config, f"transport/link/tls/{name}", value, origin)


DEPLOY_ROLES = ("router", "tracker", "robot", "plc", "module", "controller", "dashboard")


def deploy_config(role: str) -> Path:
    """The shipped zenoh config of ``role`` (``deploy/<role>.json5``), from any directory.

    The files live in the repository's ``deploy/`` and ship in the package as
    ``cell/data/deploy`` (a link to it), so an installed ``cell`` finds them too.
    """
    if role not in DEPLOY_ROLES:
        raise BusConfigError(
            f"no deploy config for {role!r}: expected one of {', '.join(DEPLOY_ROLES)}"
        )
    return Path(str(resources.files("cell.data").joinpath("deploy", f"{role}.json5")))


def free_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` with a port that was free a moment ago, for tests and launchers.

    The port is found by binding port 0 and releasing it, so another process
    may take it in between; listen on it at once.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        port = probe.getsockname()[1]
    return f"tcp/{host}:{port}"


def open_session(
    config_file: str | Path | None = None,
    *,
    cell_id: str = "lab",
    name: str = "cell",
    mode: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    lease_s: float | None = None,
    multicast_scouting: bool | None = None,
    tls: Tls | None = None,
    auth: Auth | None = None,
    keys: Path | None = None,
    identity: str | None = None,
    options: Mapping[str, Any] | None = None,
) -> Bus:
    """Open a zenoh session as a `Bus` for cell ``cell_id``; use it as a context manager.

    ``name`` says who this side is (``controller``, ``robot/r1``); it appears
    in error messages. The other arguments are those of `make_config`.
    """
    config = make_config(
        config_file,
        mode=mode,
        listen=listen,
        connect=connect,
        lease_s=lease_s,
        multicast_scouting=multicast_scouting,
        tls=tls,
        auth=auth,
        keys=keys,
        identity=identity,
        options=options,
    )
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        mode_used = json.loads(config.get_json("mode")) or "peer"
        endpoints = json.loads(config.get_json("connect/endpoints")) or json.loads(
            config.get_json("listen/endpoints")
        )
        hint = " (with usrpwd a wrong password also shows as a timeout)" if auth else ""
        listen_eps, connect_eps = endpoints_of(config)
        if any(is_secure(e) for e in listen_eps + connect_eps):
            hint += (
                " (over TLS, a certificate of another cell's CA, or a router certificate "
                "that does not name the host connected to, also fail this way)"
            )
        raise BusConfigError(
            f"{name}: cannot open a zenoh session ({mode_used}, endpoints {endpoints}): "
            f"{_zenoh_message(exc)}; is the router running and reachable?{hint}"
        ) from exc
    bus = Bus(session, cell_id=cell_id, name=name)
    bus.transport = transport_summary(config)
    bus.config = config  # a helper process may open a session like it (the lease's heartbeat)
    return bus
