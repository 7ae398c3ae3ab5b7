"""Zenoh configuration and opening a session: a JSON5 file plus overrides, TLS, user/password."""

from __future__ import annotations

import json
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
    "DEPLOY_ROLES",
    "Auth",
    "Tls",
    "deploy_config",
    "free_endpoint",
    "make_config",
    "open_session",
]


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
    options: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh config from a standard JSON5 file (or zenoh's defaults) with overrides.

    ``listen`` and ``connect`` replace the file's endpoints. ``lease_s`` sets
    ``transport/link/tx/lease``: the lease this side announces, which is how
    long a frozen process takes to be noticed by everyone else, so each agent
    sets its own. ``options`` inserts any other zenoh key (``"a/b/c": value``).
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
    if tls is not None:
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
    return config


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
        raise BusConfigError(
            f"{name}: cannot open a zenoh session ({mode_used}, endpoints {endpoints}): "
            f"{_zenoh_message(exc)}; is the router running and reachable?{hint}"
        ) from exc
    return Bus(session, cell_id=cell_id, name=name)
