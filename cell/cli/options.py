"""Options that every command spells the same way: the cell description and Rerun's sinks.

- ``--cell TOML``: the cell description, in every command that reads one (`CellFile`; the
  real-time benchmarks default to the Bath cell, `BathCellFile`).
- ``--save PATH``, ``--serve``, ``--spawn``, ``--url URL``, with ``--bind``, ``--grpc-port``
  and ``--web-port`` for the served viewer: where a Rerun recording goes, in every command
  that records (`rerun_options`). They follow Rerun's ``rr.script_add_args``: ``--save``
  an .rrd file, ``--serve`` the web viewer, ``--url`` a running viewer. Rerun's scripts
  also take ``--connect`` for that viewer; here ``--connect`` is the bus's router, so a
  running viewer is named by its ``--url`` alone.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from cell.dashboard.sinks import Sinks  # the choice of sinks only: Rerun loads when they open

__all__ = ["RERUN_PANEL", "BathCellFile", "CellFile", "rerun_options"]

F = TypeVar("F", bound=Callable[..., Any])

CellFile = Annotated[
    Path | None,
    typer.Option(
        "--cell",
        metavar="TOML",
        help="the cell description (default: the shipped one, cell/data/default_cell.toml)",
    ),
]

BathCellFile = Annotated[
    Path | None,
    typer.Option(
        "--cell",
        metavar="TOML",
        help="the cell description (default: the Bath cell, cell/data/bath_cell.toml)",
    ),
]
"""``--cell`` of the real-time benchmarks, which run the Bath seed's cell unless told."""

RERUN_PANEL = "Rerun viewer (several at once are fine)"

_SINK_NAMES = ("save", "serve", "spawn", "url", "bind", "grpc_port", "web_port")


def _sink_options(save_help: str, serve_help: str) -> dict[str, tuple[Any, Any]]:
    def option(*names: str, **kwargs: Any) -> Any:
        return typer.Option(*names, rich_help_panel=RERUN_PANEL, **kwargs)

    return {
        "save": (Annotated[Path | None, option("--save", metavar="PATH", help=save_help)], None),
        "serve": (Annotated[bool, option("--serve", help=serve_help, show_default=False)], False),
        "spawn": (
            Annotated[
                bool,
                option(
                    "--spawn", help="start the native viewer (needs a display)", show_default=False
                ),
            ],
            False,
        ),
        "url": (
            Annotated[
                str | None,
                option(
                    "--url",
                    metavar="URL",
                    help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy",
                ),
            ],
            None,
        ),
        "bind": (
            Annotated[str, option("--bind", help="address the served viewer listens on")],
            "127.0.0.1",
        ),
        "grpc_port": (
            Annotated[int, option("--grpc-port", help="port of the served recording (gRPC)")],
            9876,
        ),
        "web_port": (
            Annotated[int, option("--web-port", help="port of the served web viewer")],
            9090,
        ),
    }


def rerun_options(*, save_help: str, serve_help: str) -> Callable[[F], F]:
    """Add Rerun's sink options to a command, which gets them as one `Sinks`.

    The command declares a parameter ``rerun: Sinks`` (`cell.dashboard.sinks.Sinks`, no
    typer annotation); ``save_help`` and ``serve_help`` say what those two mean for it.
    With `cell.cli.bus_options.bus_options` it goes above that one, which resolves the
    command's ``bus: BusOptions`` (imported only for the type checker) first.
    """
    declared = _sink_options(save_help, serve_help)

    def decorate(command: F) -> F:
        signature = inspect.signature(command, eval_str=True)
        if "rerun" not in signature.parameters:
            raise TypeError(f"{command.__name__} needs a parameter `rerun: Sinks`")
        params = [p for p in signature.parameters.values() if p.name != "rerun"]
        for name in _SINK_NAMES:
            annotation, default = declared[name]
            params.append(
                inspect.Parameter(
                    name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation
                )
            )
        ordered = sorted(params, key=lambda p: p.kind)  # keyword-only after positional ones

        @functools.wraps(command)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            sinks = Sinks(**{name: kwargs.pop(name) for name in _SINK_NAMES})
            return command(*args, rerun=sinks, **kwargs)

        wrapper.__signature__ = signature.replace(parameters=ordered)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in ordered}
        return wrapper  # type: ignore[return-value]

    return decorate
