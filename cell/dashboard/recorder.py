"""The recorder: ``cell dashboard`` as a child process of the controller.

`cell execute` records every run (``runs/<run-id>/recording.rrd`` by default,
or a served or native viewer) without doing any of the work itself: the
recorder is a separate process, a subscriber on the bus like any operator's
dashboard, so a slow disk or viewer costs the control loop nothing. It runs
in its own session, so the operator's Ctrl-C reaches the controller only; the
controller finishes the recorder after its last event, and a recorder whose
parent died finishes by itself.
"""

from __future__ import annotations

import collections
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING

import cell
from cell.bus import Bus, DeadlineError
from cell.protocol import DeviceId, Keys

if TYPE_CHECKING:
    from cell.dashboard.sinks import Sinks

__all__ = ["READY", "RecorderError", "RecorderProcess", "start_recorder"]

READY = "cell dashboard: ready"
"""The line the dashboard prints once it is subscribed and its liveliness token is up."""


class RecorderError(RuntimeError):
    """The recorder did not start, did not become ready, or did not finish cleanly."""


def _chunk(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", text).strip("-") or "recorder"


class RecorderProcess:
    """A running ``cell dashboard`` child; use `wait_ready` before the run, `finish` after it."""

    def __init__(self, process: subprocess.Popen[str], name: str, cell_id: str) -> None:
        self.process = process
        self.name = name
        self.device = DeviceId("dashboard", name)
        self.token_key = Keys(cell_id).alive(self.device)
        self.output: list[str] = []
        self._errors: collections.deque[str] = collections.deque(maxlen=40)
        self._ready = threading.Event()
        self._readers = [
            threading.Thread(target=self._read, args=(process.stdout, False), daemon=True),
            threading.Thread(target=self._read, args=(process.stderr, True), daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream: IO[str] | None, errors: bool) -> None:
        if stream is None:
            return
        for line in stream:
            line = line.rstrip("\n")
            if errors:
                self._errors.append(line)
                continue
            self.output.append(line)
            if line.startswith(READY):
                self._ready.set()

    @property
    def running(self) -> bool:
        return self.process.poll() is None

    def _exited(self, what: str) -> RecorderError:
        errors = "\n".join(self._errors) or "(no output on stderr)"
        return RecorderError(
            f"the dashboard recorder {what} with exit code {self.process.returncode}:\n{errors}"
        )

    def wait_ready(self, timeout_s: float = 15.0, bus: Bus | None = None) -> None:
        """Return once the recorder is subscribed and its liveliness token is up.

        With ``bus`` (the controller's own), also wait until that bus sees the
        token: the recorder declares it after its subscriptions, so every event
        published on this bus from then on reaches the recording.
        """
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.05):
            if not self.running:
                raise self._exited("exited before it was ready")
            if time.monotonic() > deadline:
                raise RecorderError(
                    f"the dashboard recorder was not ready within {timeout_s:.1f} s "
                    f"(no {READY!r} line); is the bus reachable?"
                )
        if bus is not None:
            try:
                bus.wait_for(self.device, max(deadline - time.monotonic(), 0.1))
            except DeadlineError as exc:
                raise RecorderError(
                    f"the controller's bus does not see the recorder: {exc}"
                ) from exc

    def finish(self, timeout_s: float = 15.0) -> int:
        """Ask the recorder to drain, flush and close its sinks; wait for it; its exit code.

        Raises `RecorderError` if it has to be killed or exits with an error.
        """
        if self.running:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
                raise RecorderError(
                    f"the dashboard recorder did not finish within {timeout_s:.1f} s and was "
                    "killed; its recording may be incomplete"
                ) from None
        for reader in self._readers:
            reader.join(2.0)
        if self.process.returncode != 0:
            raise self._exited("failed")
        return self.process.returncode

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.running:
            self.finish()


def start_recorder(
    connect: Sequence[str],
    cell_id: str,
    sinks: Sinks,
    *,
    run_id: str | None = None,
    cell_file: Path | None = None,
    bus_args: Sequence[str] = (),
    rate_hz: float | None = None,
) -> RecorderProcess:
    """Start ``cell dashboard`` recording this cell into ``sinks``, as a child of this process.

    ``connect`` are the zenoh endpoints (the controller's router); ``bus_args``
    any further `cell dashboard` bus options (``--config``, TLS and user files
    of a secured deployment). ``run_id`` names the recording and becomes its
    recording id. Call `RecorderProcess.wait_ready` before the first event and
    `RecorderProcess.finish` after the last.
    """
    if not sinks.any:
        raise ValueError("start_recorder needs a sink: save, serve, spawn or url")
    name = _chunk(f"recorder-{run_id or os.getpid()}")
    args = [sys.executable, "-m", "cell", "dashboard", "--cell-id", cell_id, "--name", name]
    for endpoint in connect:
        args += ["--connect", endpoint]
    args += list(bus_args)
    if cell_file is not None:
        args += ["--cell", str(cell_file)]
    if sinks.save is not None:
        Path(sinks.save).parent.mkdir(parents=True, exist_ok=True)
    args += sinks.arguments()
    if run_id is not None:
        args += ["--run-id", run_id]
    if rate_hz is not None:
        args += ["--rate", str(rate_hz)]
    args += ["--parent-pid", str(os.getpid())]
    env = dict(os.environ)
    root = str(Path(cell.__file__).resolve().parents[1])  # also for a checkout not installed
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    process = subprocess.Popen(
        args,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # the terminal's Ctrl-C is for the controller
    )
    return RecorderProcess(process, name, cell_id)
