"""The PLC's local operator panel: a Unix socket on the PLC's host that resets the e-stop.

ISO 13850 wants the e-stop reset by a deliberate manual action where the e-stop is
(the cell, not somewhere on the network). On a real PLC that is the reset button wired
to its inputs; for the PLC agent it is this panel: a Unix socket in a directory only its
user can enter (0700, the socket 0600), whose peer must be the agent's own user or root
(SO_PEERCRED). ``cell estop --reset`` on the PLC's host is the button; nothing on the bus
can press it.

One line each way: ``reset <who>`` → ``ok <text>`` or ``refused <text>``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import struct
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["Panel", "PanelError", "default_panel_path", "request_reset"]

log = logging.getLogger(__name__)

MAX_LINE = 256
_PEERCRED = struct.Struct("3i")  # pid, uid, gid


class PanelError(RuntimeError):
    """The panel cannot be opened or reached; the message says where and what to do."""


def default_panel_path(cell_id: str, plc_id: str) -> Path:
    """Where the PLC agent of ``cell_id`` puts its panel, and ``cell estop --reset`` looks."""
    base = os.environ.get("XDG_RUNTIME_DIR") or f"/tmp/cell-{os.getuid()}"
    return Path(base) / "cell" / cell_id / f"plc-{plc_id}.panel"


class Panel:
    """The server side, in the PLC agent: ``on_reset(who)`` returns the answer's text or
    raises `ValueError` with the reason the reset is refused."""

    def __init__(self, path: Path, on_reset: Callable[[str], str]) -> None:
        self.path = Path(path)
        self._on_reset = on_reset
        if len(os.fsencode(self.path)) > 100:
            raise PanelError(f"panel path {self.path} is too long for a Unix socket (100 bytes)")
        self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        os.chmod(self.path.parent, 0o700)
        if self.path.exists():
            if _answers(self.path):
                raise PanelError(
                    f"another PLC agent serves the panel {self.path}: stop it first (a PLC "
                    "agent of this cell already runs on this host)"
                )
            self.path.unlink()
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._socket.bind(str(self.path))
        os.chmod(self.path, 0o600)
        self._socket.listen(4)
        self._socket.settimeout(0.2)
        self._closed = threading.Event()

    def serve(self) -> None:
        """Answer resets until `close`; one connection at a time (a button is pressed once)."""
        while not self._closed.is_set():
            try:
                connection, _ = self._socket.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._closed.is_set():
                    return
                raise
            with connection:
                connection.settimeout(2.0)
                try:
                    self._answer(connection)
                except OSError as exc:
                    log.warning("panel %s: %s", self.path, exc)

    def _answer(self, connection: socket.socket) -> None:
        pid, uid, _ = _PEERCRED.unpack(
            connection.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
        )
        if uid not in (os.getuid(), 0):
            _send(connection, f"refused only uid {os.getuid()} or root may reset the e-stop")
            return
        line = _read_line(connection)
        verb, _, who = line.partition(" ")
        if verb != "reset":
            _send(connection, f"refused unknown request {verb[:32]!r}; the panel only resets")
            return
        who = (who.strip() or f"pid {pid}")[:100]
        try:
            text = self._on_reset(f"{who} (local panel, pid {pid})")
        except ValueError as exc:
            _send(connection, f"refused {exc}")
        else:
            _send(connection, f"ok {text}")

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._socket.close()
        with contextlib.suppress(OSError):
            self.path.unlink()


def request_reset(path: Path, who: str, timeout_s: float = 5.0) -> str:
    """Press the panel's reset: the PLC's answer, or `PanelError` (refused, or no panel)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as client:
        client.settimeout(timeout_s)
        try:
            client.connect(str(path))
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            raise PanelError(
                f"no PLC panel at {path} ({exc.strerror}): run this on the PLC agent's host, "
                "as its user, and give --panel if it was started with one"
            ) from None
        except PermissionError:
            raise PanelError(
                f"{path}: permission denied: only the PLC agent's user or root may reset"
            ) from None
        with contextlib.suppress(OSError):  # a panel that refuses this user closes at once:
            _send(client, f"reset {who}")  # its answer says why
        try:
            answer = _read_line(client)
        except OSError as exc:
            raise PanelError(
                f"the PLC panel at {path} did not answer ({exc}): is the PLC agent running?"
            ) from None
    if not answer:
        raise PanelError(f"the PLC panel at {path} closed without an answer: see its log")
    status, _, text = answer.partition(" ")
    if status != "ok":
        raise PanelError(f"the PLC refused the reset: {text or answer}")
    return text


def _answers(path: Path) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.5)
        try:
            probe.connect(str(path))
        except OSError:
            return False
    return True


def _send(connection: socket.socket, text: str) -> None:
    connection.sendall(text.replace("\n", " ").encode("utf-8", "replace")[:MAX_LINE] + b"\n")


def _read_line(connection: socket.socket) -> str:
    data = b""
    while b"\n" not in data and len(data) < MAX_LINE:
        chunk = connection.recv(MAX_LINE)
        if not chunk:
            break
        data += chunk
    return data.split(b"\n", 1)[0].decode("utf-8", "replace")
