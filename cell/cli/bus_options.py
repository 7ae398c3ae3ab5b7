"""The bus options, declared once for every command that opens a session.

As zenoh-python's examples share ``add_config_arguments``, each command that opens a
session takes its bus options from `bus_options`, which adds them to the command's
signature and hands the command one `cell.bus.BusOptions`:

- ``--connect EP`` (repeatable): the router to connect to, e.g. ``tls/10.0.0.5:7447``;
- ``--listen EP`` (repeatable, the router, an agent and the simulated cell);
- ``--config FILE``: a zenoh JSON5 config instead of the shipped ``deploy/<role>.json5``;
- ``--keys DIR`` and ``--role NAME``: the cell's keys from ``cell keys init`` and the
  identity to present (each command knows its own: ``controller``, ``tracker-t1``, ...);
- ``--tls-ca``, ``--tls-cert``, ``--tls-key``: the TLS files one by one instead;
- ``--user`` and ``--password-file``: zenoh's user/password authentication (for the
  router, ``--password-file`` is its dictionary of ``user:password`` lines).

Beside them `PanelOption`, ``--panel SOCKET``: the PLC's local e-stop panel, which is not
on the bus (`cell agent plc`, `cell estop --reset`).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar, get_type_hints

import typer

if TYPE_CHECKING:
    from cell.bus.config import BusOptions

__all__ = ["PANEL", "PanelOption", "bus_options"]

PANEL = "Bus (zenoh)"

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS: dict[str, tuple[Any, Any]] = {
    "connect": (
        Annotated[
            list[str] | None,
            typer.Option(
                "--connect",
                metavar="EP",
                help="router endpoint, e.g. tls/10.0.0.5:7447 (repeatable; default: the config's)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "listen": (
        Annotated[
            list[str] | None,
            typer.Option(
                "--listen",
                metavar="EP",
                help="endpoint to listen on, replaces the config's (repeatable)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "config": (
        Annotated[
            Path | None,
            typer.Option(
                "--config",
                metavar="FILE",
                help="zenoh JSON5 config (default: the shipped deploy/<role>.json5)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "keys": (
        Annotated[
            Path | None,
            typer.Option(
                "--keys",
                metavar="DIR",
                help="the cell's keys from `cell keys init` (default: $CELL_KEYS or "
                "/etc/cell/keys; used for tls/ endpoints)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "role": (
        Annotated[
            str | None,
            typer.Option(
                "--role",
                metavar="NAME",
                help="identity to present from --keys (default: this command's own)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "tls_ca": (
        Annotated[
            Path | None,
            typer.Option(
                "--tls-ca",
                help="TLS root CA certificate (instead of --keys)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
    "tls_cert": (
        Annotated[
            Path | None,
            typer.Option("--tls-cert", help="TLS certificate of this side", rich_help_panel=PANEL),
        ],
        None,
    ),
    "tls_key": (
        Annotated[
            Path | None,
            typer.Option("--tls-key", help="TLS private key of this side", rich_help_panel=PANEL),
        ],
        None,
    ),
    "user": (
        Annotated[
            str | None, typer.Option("--user", help="zenoh usrpwd user", rich_help_panel=PANEL)
        ],
        None,
    ),
    "password_file": (
        Annotated[
            Path | None,
            typer.Option(
                "--password-file",
                help="file holding the usrpwd password (router: its user:password lines)",
                rich_help_panel=PANEL,
            ),
        ],
        None,
    ),
}

PanelOption = Annotated[
    Path | None,
    typer.Option(
        "--panel",
        metavar="SOCKET",
        help="the PLC's local e-stop reset panel, a Unix socket on the PLC agent's host "
        "(default: under $XDG_RUNTIME_DIR or /tmp/cell-<uid>, where `cell agent plc` puts it "
        "and `cell estop --reset` looks)",
        rich_help_panel="E-stop panel (local, not the bus)",
    ),
]
"""The PLC's panel (`cell.safety.panel`), declared once beside the bus options for the two
commands that use it: `cell agent plc` serves it, `cell estop --reset` presses it."""

_SECURITY = ("keys", "role", "tls_ca", "tls_cert", "tls_key")
SETS = {
    "client": ("connect", "config", *_SECURITY, "user", "password_file"),
    "agent": ("connect", "listen", "config", *_SECURITY, "user", "password_file"),
    "router": ("listen", "config", *_SECURITY, "password_file"),
    "launcher": ("listen", "keys"),
}
"""Which options each kind of command takes: a client connects, a router listens, an agent
may do either, and the simulated cell's launcher gives its processes the keys."""


class BusOptionError(ValueError):
    """Options that do not go together; the message names them."""


def _build(values: dict[str, Any], router: bool) -> BusOptions:
    from cell.bus.config import Auth, BusOptions, Tls  # zenoh: only when a command runs

    tls_ca, tls_cert, tls_key = values.get("tls_ca"), values.get("tls_cert"), values.get("tls_key")
    tls = None
    if tls_ca is not None:
        if values.get("keys") is not None:
            raise BusOptionError("give either --keys or --tls-ca/--tls-cert/--tls-key, not both")
        if (tls_cert is None) != (tls_key is None):
            raise BusOptionError("--tls-cert and --tls-key go together")
        tls = Tls(tls_ca, tls_cert, tls_key, mutual=tls_cert is not None)
    elif tls_cert is not None or tls_key is not None:
        raise BusOptionError("--tls-cert and --tls-key need --tls-ca")
    auth = None
    user, password_file = values.get("user"), values.get("password_file")
    if router and password_file is not None:
        auth = Auth(dictionary_file=password_file)
    elif user is not None or password_file is not None:
        if user is None or password_file is None:
            raise BusOptionError("give both --user and --password-file")
        try:
            password = Path(password_file).read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise BusOptionError(f"cannot read --password-file {password_file}: {exc}") from None
        auth = Auth(user=user, password=password)
    return BusOptions(
        connect=tuple(values.get("connect") or ()),
        listen=tuple(values.get("listen") or ()),
        config=values.get("config"),
        keys=values.get("keys"),
        identity=values.get("role"),
        tls=tls,
        auth=auth,
    )


def bus_options(command_name: str, kind: str = "client") -> Callable[[F], F]:
    """Add the bus options of ``kind`` (client, agent, router, launcher) to a command.

    ``command_name`` (``execute``) prefixes the messages of inconsistent options.
    The command declares a parameter ``bus: BusOptions`` (no typer annotation) and gets
    the options in it; inconsistent options end the command with exit status 2 and a
    message, as typer's own usage errors do.
    """
    names = SETS[kind]

    def decorate(command: F) -> F:
        signature = inspect.signature(command)
        if "bus" not in signature.parameters:
            raise TypeError(f"{command.__name__} needs a parameter `bus: BusOptions`")
        # BusOptions is imported only under TYPE_CHECKING (zenoh is heavy): stand in for it.
        hints = get_type_hints(command, localns={"BusOptions": object}, include_extras=True)
        params = [
            p.replace(annotation=hints.get(p.name, p.annotation))
            for p in signature.parameters.values()
            if p.name != "bus"
        ]
        for name in names:
            annotation, default = _OPTIONS[name]
            params.append(
                inspect.Parameter(
                    name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation
                )
            )
        ordered = sorted(params, key=lambda p: p.kind)  # keyword-only after positional ones

        @functools.wraps(command)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            values = {name: kwargs.pop(name, None) for name in names}
            try:
                options = _build(values, router=kind == "router")
            except BusOptionError as exc:
                typer.echo(f"cell {command_name}: {exc}", err=True)
                raise typer.Exit(2) from None
            return command(*args, bus=options, **kwargs)

        wrapper.__signature__ = signature.replace(parameters=ordered)  # type: ignore[attr-defined]
        annotations = {p.name: p.annotation for p in ordered}
        wrapper.__annotations__ = annotations
        return wrapper  # type: ignore[return-value]

    return decorate
