"""The lease holder's heartbeat to the robot, sent by a small process of its own.

The robot stops a motion whose heartbeat has been silent for 200 ms (`cell.safety.lease`).
Sent from a thread of the controller, the heartbeat shares the controller's interpreter:
a garbage collection, a busy console or a loaded host held it back for more than 200 ms in
full runs on a 2-core machine, and the robot stopped for no fault. So a sidecar process,
which does nothing else, sends it. It sends only while its controller is well:

- it ends when the controller is gone (it checks its parent every heartbeat) or closes
  its stdin;
- it stops at once when the controller's process is stopped (SIGSTOP, a debugger: its
  state in ``/proc`` is ``T``), so a frozen controller still stops the robot within the
  watchdog;
- it stops when the controller's pulse, a byte on its stdin every heartbeat, has not come
  for `PULSE_TIMEOUT_S`: a controller whose Python is wedged stops the robot too, a little
  later.

The sidecar is `cell.safety.heartbeat` (it imports nothing of the cell but that module,
so that it starts in a fraction of a second); `HeartbeatSidecar` starts it. Where no
session config is known (a `Bus` built by hand), `cell.clients.robot.HeartbeatSender`
sends from a thread instead.
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from cell.clients.freeze import awake
from cell.protocol import Empty, LeaseGrant, encode
from cell.protocol.codec import HEADER_SIZE

__all__ = ["READY_TIMEOUT_S", "HeartbeatSidecar"]

READY_TIMEOUT_S = 20.0


class HeartbeatSidecar:
    """The sidecar for one lease: started with the lease, closed with it."""

    def __init__(self, config: zenoh.Config, key: str, grant: LeaseGrant) -> None:
        self.grant = grant
        self.failed: str | None = None
        self._closed = threading.Event()
        with tempfile.NamedTemporaryFile(
            "w", prefix="cell-heartbeat-", suffix=".json5", delete=False
        ) as file:
            file.write(str(config))  # 0600: it names the controller's key files
            self._config = Path(file.name)
        header = encode(Empty())[:HEADER_SIZE].hex()  # the protocol's version, from here
        command = [
            sys.executable, "-m", "cell.safety.heartbeat", "--config", str(self._config),
            "--key", key, "--lease", grant.lease, "--holder", grant.holder,
            "--period", str(grant.heartbeat_s), "--parent", str(os.getpid()),
            "--header", header,
        ]  # fmt: skip
        self._process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=None,
        )
        try:
            self._wait_ready()
        except BaseException:
            self.close()
            raise
        self._pulse = threading.Thread(target=self._beat, name="cell heartbeat pulse", daemon=True)
        awake.started()
        self._pulse.start()

    def _wait_ready(self) -> None:
        assert self._process.stdout is not None
        ready, _, _ = select.select([self._process.stdout], [], [], READY_TIMEOUT_S)
        line = self._process.stdout.readline() if ready else b""
        if line.strip() != b"ready":
            raise RuntimeError(
                f"the heartbeat's process did not start within {READY_TIMEOUT_S:g} s "
                f"({line.decode(errors='replace').strip() or 'no answer'})"
            )

    def _beat(self) -> None:
        """The controller's pulse to its sidecar, and the controller's own tick."""
        assert self._process.stdin is not None
        try:
            while not self._closed.wait(self.grant.heartbeat_s):
                awake.tick(time.monotonic())
                self._process.stdin.write(b".")
                self._process.stdin.flush()
        except (BrokenPipeError, ValueError, OSError) as exc:
            if not self._closed.is_set():
                self.failed = f"the heartbeat's process is gone ({exc})"
        finally:
            awake.stopped()

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError, ValueError):
            if self._process.stdin is not None:
                self._process.stdin.close()  # EOF: the sidecar ends
        try:
            self._process.wait(2.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        if self._process.stdout is not None:
            self._process.stdout.close()
        self._config.unlink(missing_ok=True)
