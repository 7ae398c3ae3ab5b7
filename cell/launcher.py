"""Launching the simulated cell: a router and every agent as separate processes.

`SimCell` starts ``cell router`` and one ``cell agent <kind>`` process per device of the
cell description, each from its shipped ``deploy/<role>.json5`` with the endpoint
overridden, and waits until every agent holds its liveliness token. Leaving it stops them
cleanly: SIGINT to the agents, then SIGTERM, then SIGKILL for one that hangs; the router
goes last. The children die with the launcher (PR_SET_PDEATHSIG), so none is orphaned even
if it is killed. This is the one place on the controller side that starts ``devices``
code, and it does so by module name in subprocesses only.

Without keys the simulated cell stays on loopback, on plain TCP, without access control,
and says so (`SimCell.transport`); it refuses any other address. With the cell's keys
(``keys``, from ``cell keys init``) it listens on ``tls/`` with mutual TLS and the access
control of the cell, the simulation's ``sim/**`` grants included: each agent presents its
device's certificate.

The PLC agent starts with its e-stop latched (a restart is not a reset). `SimCell` is the
simulated cell's local operator: once every agent is alive it resets the e-stop at the
PLC's panel, as the operator does after powering up a cell (`reset_estop` does it again).

`agents_reachable` tells ``cell execute`` whether a cell's agents are already on a router.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import zenoh

import cell as cell_package
from cell.bus import (
    BusConfigError,
    BusOptions,
    check_keys,
    deploy_config,
    free_endpoint,
    is_loopback,
    is_secure,
    make_config,
    open_session,
)
from cell.celldesc import CellDescription, cell_devices, load_cell
from cell.deployment import INSECURE_NOTE
from cell.protocol import DEVICE_KINDS, DeviceId, Keys, parse_key
from cell.protocol.access import CONTROLLER, identities
from cell.safety.panel import PanelError, request_reset

__all__ = [
    "SIM_ENDPOINT",
    "SimCell",
    "SimCellError",
    "agent_command",
    "agents_reachable",
    "cell_devices",
    "router_command",
    "stop_processes",
]

SIM_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where ``cell sim`` listens by default, and where ``cell execute`` looks for it."""
START_TIMEOUT_S = 90.0
"""How long a simulated cell may take to be all alive on a loaded machine."""
INTERRUPT_GRACE_S = 5.0  # after SIGINT, before SIGTERM
TERMINATE_GRACE_S = 3.0  # after SIGTERM, before SIGKILL
_PR_SET_PDEATHSIG = 1


class SimCellError(RuntimeError):
    """The simulated cell did not start; the message quotes the failing process's log."""


def _python() -> list[str]:
    return [sys.executable, "-m", "cell"]


def router_command(
    listen: str, cell_file: Path | None = None, keys: Path | None = None
) -> list[str]:
    """``cell router`` of a simulated cell from the shipped ``deploy/router.json5``.

    With ``keys``, mutual TLS and the cell's access control with the sim grants.
    """
    command = [*_python(), "router", "--config", str(deploy_config("router")), "--listen", listen]
    if cell_file is not None:
        command += ["--cell", str(cell_file)]
    if keys is not None:
        command += ["--keys", str(keys), "--simulated"]
    return command


def agent_command(
    device: DeviceId,
    connect: str,
    cell_file: Path,
    seed: int | None = None,
    keys: Path | None = None,
    panel: Path | None = None,
) -> list[str]:
    """``cell agent`` for ``device`` from its shipped ``deploy/<kind>.json5``.

    With ``keys``, it presents the device's certificate from there; a PLC agent serves its
    reset panel at ``panel``.
    """
    command = [
        *_python(),
        "agent",
        device.kind,
        "--id",
        device.id,
        "--config",
        str(deploy_config(device.kind)),
        "--connect",
        connect,
        "--cell",
        str(cell_file),
    ]
    if seed is not None:
        command += ["--seed", str(seed)]
    if keys is not None:
        command += ["--keys", str(keys)]
    if panel is not None and device.kind == "plc":
        command += ["--panel", str(panel)]
    return command


def _child_setup() -> None:  # pragma: no cover - runs in the child between fork and exec
    """The child dies with its parent: no orphan agent, even if the launcher is killed."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _environment() -> dict[str, str]:
    """The children import this very ``cell`` and ``devices``, installed or not."""
    root = str(Path(cell_package.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}


def spawn(command: Sequence[str], log: Path | None) -> subprocess.Popen[bytes]:
    """Start one process of the cell in a session of its own (Ctrl-C goes to the launcher)."""
    output = open(log, "ab") if log is not None else None  # noqa: SIM115 - the child owns it
    try:
        return subprocess.Popen(
            list(command),
            stdin=subprocess.DEVNULL,
            stdout=output,
            stderr=subprocess.STDOUT if output is not None else None,
            env=_environment(),
            start_new_session=True,
            preexec_fn=_child_setup if sys.platform == "linux" else None,
        )
    finally:
        if output is not None:
            output.close()


def stop_processes(
    processes: Mapping[str, subprocess.Popen[bytes]],
    interrupt_grace_s: float = INTERRUPT_GRACE_S,
    terminate_grace_s: float = TERMINATE_GRACE_S,
) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, waiting between; a ``router`` entry stops last."""
    agents = {name: p for name, p in processes.items() if name != "router"}
    routers = {name: p for name, p in processes.items() if name == "router"}
    for group in (agents, routers):
        running = [p for p in group.values() if p.poll() is None]
        for sig, grace in (
            (signal.SIGINT, interrupt_grace_s),
            (signal.SIGTERM, terminate_grace_s),
            (signal.SIGKILL, 5.0),
        ):
            for process in running:
                with contextlib.suppress(ProcessLookupError):
                    process.send_signal(sig)
            deadline = time.monotonic() + grace
            for process in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(max(deadline - time.monotonic(), 0.0))
            running = [p for p in running if p.poll() is None]
            if not running:
                break


def _client_endpoint(listen: str, keys: Path | None) -> str:
    """Where clients connect to a router listening on ``listen``; refuses what is not allowed.

    Without keys only ``tcp/`` on loopback; with keys only ``tls/``.
    """
    protocol, _, address = listen.partition("/")
    host, _, port = address.rpartition(":")
    if not port.isdigit() or protocol not in ("tcp", "tls"):
        raise SimCellError(
            f"the simulated cell listens on tcp/<host>:<port> or tls/<host>:<port>, not {listen!r}"
        )
    if keys is None and not (protocol == "tcp" and is_loopback(listen)):
        raise SimCellError(
            f"the simulated cell listens on {listen} only with TLS: without the cell's keys it "
            f"stays on loopback (e.g. {SIM_ENDPOINT}); for other hosts make keys with `cell "
            "keys init` and listen on tls/<address>:<port> with them (docs/deploy.md)"
        )
    if keys is not None and not is_secure(listen):
        raise SimCellError(f"with the cell's keys the simulated cell listens on tls/, not {listen}")
    host = host.strip("[]")
    if host in ("0.0.0.0", "::", ""):
        host = "localhost" if protocol == "tls" else "127.0.0.1"
    return f"{protocol}/{host}:{port}"


def _tail(log: Path | None, lines: int = 15) -> str:
    if log is None or not log.exists():
        return ""
    text = log.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:]
    return "\n".join(f"    {line}" for line in text)


def agents_reachable(
    endpoint: str, cell_id: str, timeout_s: float, bus: BusOptions | None = None
) -> bool:
    """Whether any device agent of cell ``cell_id`` holds a token at the router ``endpoint``.

    ``bus`` gives the keys (and config) to reach a TLS router with, as the controller.
    """
    tokens = Keys(cell_id).alive_all()
    options = bus or BusOptions()
    try:
        config = make_config(
            options.config or deploy_config("controller"),
            **{**options.session_args(CONTROLLER), "connect": [endpoint], "listen": None},
            options={"connect/timeout_ms": max(1, round(timeout_s * 1000))},
        )
        session = zenoh.open(config)
    except (BusConfigError, zenoh.ZError):
        return False
    try:
        replies = session.liveliness().get(tokens, timeout=timeout_s)
        for reply in replies:
            if reply.ok is None:
                continue
            with contextlib.suppress(ValueError):
                device = parse_key(str(reply.ok.key_expr)).device
                if device is not None and device.kind in DEVICE_KINDS:
                    return True
        return False
    finally:
        session.close()


class SimCell:
    """The simulated cell as processes: a router and every agent; a context manager.

    ``cell`` defaults to the shipped default cell, the one the tasks use; ``seed``
    replaces its ``sim.seed``. ``listen`` is the router's endpoint (default: a free port
    on 127.0.0.1); ``endpoint`` is where the controller connects. Each process's output
    goes to ``<runs_dir or a temporary directory>/simcell-*/<name>.log`` when ``quiet``,
    to this terminal otherwise. Without ``keys`` the cell is on loopback only, plain TCP;
    with ``keys`` (a directory from ``cell keys init`` naming ``listen``'s host for the
    router) it runs with mutual TLS and the cell's access control. The PLC's reset panel is
    ``panel`` (default: a socket in a temporary directory of its own; `cell sim` gives the
    default path, where ``cell estop --reset`` looks).
    """

    def __init__(
        self,
        cell: CellDescription | None = None,
        *,
        seed: int | None = None,
        listen: str | None = None,
        runs_dir: Path | None = None,
        quiet: bool = True,
        start_timeout_s: float = START_TIMEOUT_S,
        keys: Path | None = None,
        panel: Path | None = None,
    ) -> None:
        description = cell if cell is not None else load_cell()
        if seed is not None:
            sim = description.sim.model_copy(update={"seed": seed})
            description = description.model_copy(update={"sim": sim})
        self.cell = description
        self.keys = keys
        self.listen = listen or (
            free_endpoint() if keys is None else free_endpoint().replace("tcp/", "tls/")
        )
        self.endpoint = _client_endpoint(self.listen, keys)
        self.bus = BusOptions(connect=(self.endpoint,), keys=keys)
        if keys is not None:
            for name in identities(cell_devices(description)):
                try:
                    check_keys(keys, name)
                except BusConfigError as exc:
                    raise SimCellError(str(exc)) from None
        self.runs_dir = runs_dir
        self.quiet = quiet
        self.start_timeout_s = start_timeout_s
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.startup_s: float | None = None
        self.directory: Path | None = None
        self._panel_directory: Path | None = None
        if panel is None:
            self._panel_directory = Path(tempfile.mkdtemp(prefix="cell-panel-"))
            panel = self._panel_directory / "plc.panel"
        self.panel = panel

    @property
    def transport(self) -> str:
        """How the cell's processes talk, for the operator."""
        if self.keys is None:
            return INSECURE_NOTE
        return f"mutual TLS with the keys in {self.keys}, the cell's access control (sim/** open)"

    # -- lifecycle ----------------------------------------------------------------------------
    def __enter__(self) -> SimCell:
        started = time.monotonic()
        base = self.runs_dir
        if base is not None:
            base.mkdir(parents=True, exist_ok=True)
        self.directory = Path(tempfile.mkdtemp(prefix="simcell-", dir=base))
        self.cell_file = self.directory / "cell.json"
        self.cell_file.write_text(
            json.dumps(self.cell.model_dump(mode="json", by_alias=True), indent=1),
            encoding="utf-8",
        )
        try:
            self._start("router", router_command(self.listen, self.cell_file, self.keys))
            for device in cell_devices(self.cell):
                self._start(str(device), self._agent_command(device))
            self.wait_alive([str(d) for d in cell_devices(self.cell)], self.start_timeout_s)
            self.reset_estop()
        except BaseException:
            self.close()
            raise
        self.startup_s = time.monotonic() - started
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Stop every process (SIGINT, SIGTERM, SIGKILL); no orphan survives."""
        stop_processes(self.processes)
        if self._panel_directory is not None:
            shutil.rmtree(self._panel_directory, ignore_errors=True)

    def reset_estop(self, who: str = "the simulated cell's operator") -> str:
        """Reset the e-stop at the PLC's panel, as its local operator does; the PLC's answer.

        Raises `SimCellError` when the PLC refuses (the safety chain is open) or its panel
        does not answer.
        """
        try:
            return request_reset(self.panel, who)
        except PanelError as exc:
            raise SimCellError(f"the e-stop could not be reset: {exc}") from exc

    def _start(self, name: str, command: Sequence[str]) -> None:
        log = None
        if self.quiet:
            assert self.directory is not None
            log = self.logs[name] = self.directory / f"{name.replace('/', '-')}.log"
        self.processes[name] = spawn(command, log)

    def wait_alive(self, names: Sequence[str], timeout_s: float) -> None:
        """Wait until the named agents hold their tokens; a process that exits is an error."""
        deadline = time.monotonic() + timeout_s
        devices = {name: DeviceId.parse(name) for name in names}
        try:
            launcher = open_session(
                deploy_config("controller"),
                cell_id=self.cell.id,
                name="launcher",
                **self.bus.session_args(CONTROLLER),
                options={"connect/timeout_ms": max(1, round(timeout_s * 1000))},
            )
        except BusConfigError as exc:
            raise SimCellError(f"{exc}\n  router:\n{_tail(self.logs.get('router'))}") from None
        with launcher as bus:
            watch = bus.presence()
            waiting = dict(devices)
            while waiting:
                for name, device in list(waiting.items()):
                    if watch.is_alive(device):
                        del waiting[name]
                for name, process in self.processes.items():
                    if process.poll() is not None:
                        raise SimCellError(
                            f"{name} exited with status {process.returncode} while the "
                            f"simulated cell started:\n{_tail(self.logs.get(name))}"
                        )
                if not waiting:
                    break
                if time.monotonic() > deadline:
                    tails = "\n".join(
                        f"  {name}:\n{_tail(self.logs.get(name))}" for name in waiting
                    )
                    raise SimCellError(
                        f"{', '.join(waiting)} did not come alive within {timeout_s:g} s at "
                        f"{self.endpoint}:\n{tails}"
                    )
                time.sleep(0.05)

    # -- fault injection ------------------------------------------------------------------------
    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to a process of the cell (``router``, ``tracker/t1``, ...)."""
        try:
            process = self.processes[name]
        except KeyError:
            raise KeyError(f"no process {name!r}; processes: {', '.join(self.processes)}") from None
        process.send_signal(sig)
        if sig == signal.SIGKILL:
            process.wait(10.0)

    def restart(self, name: str, timeout_s: float = START_TIMEOUT_S) -> None:
        """Start agent ``name`` again (after `kill`) and wait until it is alive."""
        old = self.processes.get(name)
        if old is not None and old.poll() is None:
            stop_processes({name: old})
        device = DeviceId.parse(name)
        self._start(name, self._agent_command(device))
        self.wait_alive([name], timeout_s)
        if device.kind == "plc":
            self.reset_estop()

    def _agent_command(self, device: DeviceId) -> list[str]:
        return agent_command(
            device, self.endpoint, self.cell_file, keys=self.keys, panel=self.panel
        )
