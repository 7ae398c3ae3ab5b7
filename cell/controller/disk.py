"""Disks fill up: room for a run before it starts, and a recording that gives way to the journal.

Before a run, the disk holding the runs folder must have `RUN_MIN_FREE_BYTES` free (the
journal, the report, the store's reserve), or nothing starts. A recording is started only
with `RECORDING_MIN_FREE_BYTES` free where it is saved; during the run `RecordingGuard`
drops it (stops the recorder, deletes the file, warns) when free space there falls below
`RECORDING_FLOOR_BYTES`, so that the recording never takes the journal's room. The run
goes on without it.
"""

from __future__ import annotations

import logging
import shutil
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "RECORDING_FLOOR_BYTES",
    "RECORDING_MIN_FREE_BYTES",
    "RUN_MIN_FREE_BYTES",
    "RecordingGuard",
    "free_bytes",
    "megabytes",
]

log = logging.getLogger(__name__)

RUN_MIN_FREE_BYTES = 16 << 20
"""A run needs this much free: its journal (a few kB a task), its report, the store's 4 MB
reserve, and SQLite's WAL before a checkpoint."""
RECORDING_MIN_FREE_BYTES = 256 << 20
"""A recording is started only with this much free where it goes (a hexapod run records
tens of MB)."""
RECORDING_FLOOR_BYTES = 64 << 20
"""Below this much free the recording is dropped, so that the journal keeps its room."""
GUARD_PERIOD_S = 0.5


def free_bytes(path: Path) -> int:
    """Free bytes on the filesystem that holds ``path`` (or would: its nearest existing
    ancestor)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return shutil.disk_usage(candidate).free
    return shutil.disk_usage(Path.cwd()).free


def megabytes(count: int) -> str:
    return f"{count / 1e6:.1f} MB"


class RecordingGuard:
    """Watches the free space where a recording is saved; below the floor, drops it.

    ``stop`` ends the recorder (the caller's way: kill the process); the file is then
    deleted, and ``warn`` told once, on this guard's thread.
    """

    def __init__(
        self,
        recording: Path,
        stop: Callable[[], Any],
        warn: Callable[[str], None],
        floor_bytes: int = RECORDING_FLOOR_BYTES,
    ) -> None:
        self.recording = recording
        self.floor_bytes = floor_bytes
        self.dropped: str | None = None
        self._stop, self._warn = stop, warn
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recording guard", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._closed.wait(GUARD_PERIOD_S):
            free = free_bytes(self.recording)
            if free >= self.floor_bytes:
                continue
            self.dropped = (
                f"the recording was dropped: {megabytes(free)} free where it was saved, less "
                f"than the {megabytes(self.floor_bytes)} kept for the run's journal; the run "
                "goes on without it"
            )
            try:
                self._stop()
            except Exception:
                log.exception("the recorder did not stop")
            self.recording.unlink(missing_ok=True)
            self._warn(f"warning: {self.dropped}")
            return

    def close(self) -> None:
        self._closed.set()
        if self._thread is not threading.current_thread():
            self._thread.join(2.0)
