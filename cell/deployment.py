"""A cell's router config: its endpoints, its keys and the access control of its cell.

`router_config` is what ``cell router`` runs (and ``cell keys init`` writes out for
``zenohd``): the shipped ``deploy/router.json5`` (or ``--config``) with

- the router's TLS files from the cell's keys (identity ``router``);
- the access control generated for the cell description (`cell.protocol.access.grants`,
  `cell.bus.acl.access_control`), with the ``sim/**`` grants only for a simulated cell;
- the admin space readable, so that a controller can see which session holds a device's
  liveliness token (`cell.clients.provenance`); the ACL lets only the controller read it.

On plain TCP the router can only be on loopback (`cell.bus.make_config` refuses anything
else); there the access control is switched off, since without certificates no session
has an identity, and `router_config` says so in its notes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from cell.bus import BusOptions, deploy_config, make_config
from cell.bus.acl import access_control
from cell.bus.config import endpoints_of, is_secure
from cell.celldesc import CellDescription, cell_devices
from cell.protocol.access import ROUTER, grants

__all__ = ["ADMIN_SPACE", "RouterConfig", "json5", "router_config", "router_json5"]

ADMIN_SPACE = {"enabled": True, "permissions": {"read": True, "write": False}}
"""Readable, never writable: a controller reads who holds a token; nobody changes the router."""

INSECURE_NOTE = (
    "plain TCP on loopback: no TLS and no access control, so any process on this host "
    "can command the cell; across hosts use tls/ endpoints with `cell keys init` keys "
    "(docs/deploy.md)"
)


@dataclass
class RouterConfig:
    """The router's zenoh config, and what to tell the operator about it."""

    config: zenoh.Config
    source: Path
    secure: bool
    notes: list[str] = field(default_factory=list)

    @property
    def listen(self) -> list[str]:
        return endpoints_of(self.config)[0]


def router_config(
    cell: CellDescription,
    bus: BusOptions,
    *,
    lease_s: float | None = None,
    simulated: bool = False,
) -> RouterConfig:
    """The router of ``cell`` with ``bus``'s config file, endpoints and keys.

    Raises `cell.bus.BusConfigError` for a plain endpoint off loopback or missing keys.
    """
    file = bus.config if bus.config is not None else deploy_config("router")
    config = make_config(
        file,
        mode="router",
        listen=list(bus.listen) or None,
        lease_s=lease_s,
        keys=bus.keys,
        identity=bus.identity or ROUTER,
        tls=bus.tls,
        auth=bus.auth,
        options={"adminspace": ADMIN_SPACE},
    )
    secure = any(is_secure(e) for e in endpoints_of(config)[0])
    result = RouterConfig(config, Path(file), secure)
    if secure:
        block = access_control(cell.id, grants(cell.id, cell_devices(cell), simulation=simulated))
        config.insert_json5("access_control", json.dumps(block))
        names = ", ".join(p["id"] for p in block["policies"])
        sim = "; sim/** open to the sim agents (simulated cell)" if simulated else ""
        result.notes.append(
            f"mutual TLS; access control of cell {cell.id!r} for {names}, every other "
            f"certificate or key denied{sim}"
        )
    else:
        config.insert_json5("access_control/enabled", "false")
        result.notes.append(INSECURE_NOTE)
    return result


def router_json5(
    cell: CellDescription,
    bus: BusOptions,
    *,
    keys_on_host: Path | None = None,
    simulated: bool = False,
) -> str:
    """The router's config as a standalone JSON5 file (for ``zenohd -c``), keys and ACL in.

    The TLS files are ``bus.keys``'s, or, with ``keys_on_host``, the same names in that
    directory: where they will be on the router's host.
    """
    built = router_config(cell, bus, simulated=simulated)
    sections: dict[str, Any] = {}
    for key in (
        "mode",
        "listen",
        "scouting/multicast/enabled",
        "scouting/gossip/enabled",
        "transport/link/tx",
        "transport/link/tls",
        "adminspace",
        "access_control",
    ):
        value = json.loads(built.config.get_json(key))
        parts = key.split("/")
        node = sections
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        if isinstance(value, dict):
            value = {k: v for k, v in value.items() if v is not None}
        if key == "transport/link/tls" and keys_on_host is not None:
            value = {
                k: str(keys_on_host / Path(v).name) if isinstance(v, str) else v
                for k, v in value.items()
            }
        node[parts[-1]] = value
    header = (
        f"// The router of cell {cell.id!r}, written by `cell keys init`: mutual TLS with the\n"
        "// cell's keys and the access control generated from the cell description. Run it\n"
        "// with `cell router --keys DIR --cell ...` (which builds the same) or\n"
        "// `zenohd -c router.json5`. Regenerate it when a device is added.\n"
    )
    return header + json.dumps(sections, indent=2) + "\n"


def json5(value: Any, indent: int = 0) -> str:
    """``value`` as JSON5 as deploy/ writes it: bare keys, trailing commas, short lists inline."""
    pad = "  " * indent
    if isinstance(value, dict):
        items = [f"{pad}  {key}: {json5(item, indent + 1)}," for key, item in value.items()]
        return "{\n" + "\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list):
        if all(isinstance(item, str) for item in value):
            inline = "[" + ", ".join(json.dumps(item) for item in value) + "]"
            if len(inline) + len(pad) < 90:
                return inline
            return "[\n" + "\n".join(f"{pad}  {json.dumps(i)}," for i in value) + f"\n{pad}]"
        return "[\n" + "\n".join(f"{pad}  {json5(i, indent + 1)}," for i in value) + f"\n{pad}]"
    return json.dumps(value)
