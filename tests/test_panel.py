"""The PLC's local reset panel (`cell.safety.panel`): only its user or root may press it."""

from __future__ import annotations

import os
import shutil
import socket
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.safety.panel import Panel, PanelError, request_reset

NOBODY = 65534


@pytest.fixture
def panel() -> Iterator[tuple[Panel, list[str]]]:
    pressed: list[str] = []
    base = Path(tempfile.mkdtemp(prefix="cell-panel-"))  # short, and open to other users
    os.chmod(base, 0o755)

    def on_reset(who: str) -> str:
        if who.startswith("refuse"):
            raise ValueError("the safety chain is open: close it first")
        pressed.append(who)
        return "e-stop reset"

    served = Panel(base / "run" / "plc-p1.panel", on_reset)
    thread = threading.Thread(target=served.serve, daemon=True)
    thread.start()
    try:
        yield served, pressed
    finally:
        served.close()
        thread.join(5.0)
        shutil.rmtree(base, ignore_errors=True)


def _press_as(uid: int, path: Path) -> str:
    """Press the panel from a child process that runs as ``uid`` (forked: the interpreter
    of a venv under /root is not another user's to run)."""
    read, write = os.pipe()
    child = os.fork()
    if child == 0:  # pragma: no cover - the child
        try:
            os.close(read)
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            try:
                answer = f"ok {request_reset(path, 'intruder', 2.0)}"
            except PanelError as exc:
                answer = f"error {exc}"
            os.write(write, answer.encode())
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        answer = pipe.read().decode()
    os.waitpid(child, 0)
    return answer


def test_the_agents_user_resets_through_a_private_socket(panel: tuple[Panel, list[str]]) -> None:
    served, pressed = panel
    assert stat.S_IMODE(served.path.parent.stat().st_mode) == 0o700
    assert stat.S_IMODE(served.path.stat().st_mode) == 0o600
    assert request_reset(served.path, "operator") == "e-stop reset"
    assert len(pressed) == 1
    assert pressed[0].startswith("operator (local panel, pid ")


def test_a_refused_reset_and_a_missing_panel_say_why(
    panel: tuple[Panel, list[str]], tmp_path: Path
) -> None:
    served, pressed = panel
    with pytest.raises(PanelError, match="refused the reset: the safety chain is open"):
        request_reset(served.path, "refuse me")
    with pytest.raises(PanelError, match=r"no PLC panel at .*run this on the PLC agent's host"):
        request_reset(tmp_path / "elsewhere.panel", "operator")
    assert pressed == []


def test_a_second_panel_on_the_same_path_is_refused(panel: tuple[Panel, list[str]]) -> None:
    served, _ = panel
    with pytest.raises(PanelError, match="another PLC agent serves the panel"):
        Panel(served.path, lambda who: "")


@pytest.mark.skipif(os.geteuid() != 0, reason="runs a process as another user: root only")
def test_another_user_cannot_press_it_even_through_an_open_directory(
    panel: tuple[Panel, list[str]],
) -> None:
    served, pressed = panel
    answer = _press_as(NOBODY, served.path)
    assert answer.startswith("error"), answer
    assert "permission denied" in answer, answer
    # with the directory and the socket opened to all, the peer's uid still refuses it
    os.chmod(served.path.parent, 0o755)
    os.chmod(served.path, 0o666)
    answer = _press_as(NOBODY, served.path)
    assert answer.startswith("error"), answer
    assert "only uid 0 or root may reset" in answer, answer
    assert pressed == []


def test_a_panel_that_closes_without_an_answer_is_a_panel_error(tmp_path: Path) -> None:
    """Not a traceback: a broken pipe or an empty answer names the panel."""
    path = tmp_path / "panel.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(str(path))
        server.listen(1)

        def close_at_once() -> None:
            connection, _ = server.accept()
            connection.close()

        closer = threading.Thread(target=close_at_once)
        closer.start()
        with pytest.raises(PanelError, match=r"closed without an answer|did not answer"):
            request_reset(path, "operator", 2.0)
        closer.join(5.0)
