"""``cell keys init``: the CA, keys and certificates of a cell, and its router's config."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli import app
from cell.cli.options import CellFile

keys_app = typer.Typer(
    help="The cell's keys: mutual TLS identities for the bus.", no_args_is_help=True
)
app.add_typer(keys_app, name="keys")


@keys_app.command("init")
def init(
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR", help="directory to write the keys into")
    ] = Path("keys"),
    cell: CellFile = None,
    router_host: Annotated[
        list[str] | None,
        typer.Option(
            "--router-host",
            metavar="HOST",
            help="name or address clients reach the router by, in its certificate "
            "(repeatable; localhost and 127.0.0.1 are always in)",
        ),
    ] = None,
    days: Annotated[int, typer.Option(min=1, help="validity of the certificates, days")] = 825,
    installed_at: Annotated[
        Path,
        typer.Option(
            metavar="DIR",
            help="where the files will be on each host; router.json5 refers to them there",
        ),
    ] = Path("/etc/cell/keys"),
    force: Annotated[
        bool, typer.Option("--force", help="replace existing keys (locks out the old ones)")
    ] = False,
) -> None:
    """Create a CA, a key and certificate per role and device of the cell, and router.json5.

    One identity each for the router, the controller, the dashboard and every device of
    the cell description (tracker-<id>, robot-<id>, plc-<id>, module-<id>); the
    certificate's common name is the identity, which the router's access control checks.
    Private keys are written 0600, certificates 0644. Copy ca.pem and each host's own
    identities to that host; ca.key stays here (docs/deploy.md).
    """
    from cell.bus import BusConfigError, BusOptions
    from cell.celldesc import CellDescriptionError, cell_devices, load_cell
    from cell.certificates import CA, DEFAULT_ROUTER_HOSTS, KeysError, issue
    from cell.deployment import router_json5
    from cell.protocol.access import ROUTER, identities

    try:
        description = load_cell(cell)
    except CellDescriptionError as exc:
        typer.echo(f"cell keys init: {exc}", err=True)
        raise typer.Exit(2) from None
    names = identities(cell_devices(description))
    hosts = list(dict.fromkeys([*(router_host or []), *DEFAULT_ROUTER_HOSTS]))
    try:
        issue(out, description.id, names, router_hosts=hosts, days=days, force=force)
        host = hosts[0]
        options = BusOptions(keys=out, identity=ROUTER)
        text = router_json5(description, options, keys_on_host=installed_at)
        (out / "router.json5").write_text(text, encoding="utf-8")
    except (KeysError, BusConfigError) as exc:
        typer.echo(f"cell keys init: {exc}", err=True)
        raise typer.Exit(1) from None
    except OSError as exc:
        typer.echo(f"cell keys init: cannot write {out / 'router.json5'}: {exc}", err=True)
        raise typer.Exit(1) from None
    rows = [
        (f"{CA}.pem", "the cell's CA: copy it to every host"),
        (f"{CA}.key", "signs the others: keep it here, on no host of the cell"),
        *((f"{n}.pem, {n}.key", f"identity {n}: copy to the host that runs it") for n in names),
        ("router.json5", f"the router's config and access control, for zenohd ({installed_at})"),
    ]
    width = max(len(name) for name, _ in rows)
    typer.echo(f"cell keys init: keys of cell {description.id!r} in {out}:")
    for name, what in rows:
        typer.echo(f"  {name:<{width}}  {what}")
    typer.echo(
        f"Clients reach the router as tls/{host}:7447 (its certificate names "
        f"{', '.join(hosts)}). Private keys are 0600: copy them with their mode "
        "(docs/deploy.md)."
    )


@keys_app.command("acl")
def acl(
    cell: CellFile = None,
    simulated: Annotated[
        bool, typer.Option("--simulated", help="include the sim agents' grants on sim/**")
    ] = False,
) -> None:
    """Print the router's access_control block for a cell, as JSON5.

    It is what `cell router` enforces and `cell keys init` writes into router.json5,
    generated from the cell's devices and the key tree of cell.protocol.
    """
    from cell.bus.acl import access_control
    from cell.celldesc import CellDescriptionError, cell_devices, load_cell
    from cell.deployment import json5
    from cell.protocol.access import grants

    try:
        description = load_cell(cell)
    except CellDescriptionError as exc:
        typer.echo(f"cell keys acl: {exc}", err=True)
        raise typer.Exit(2) from None
    devices = cell_devices(description)
    block = access_control(description.id, grants(description.id, devices, simulation=simulated))
    typer.echo(f"access_control: {json5(block, 1)},")
