"""The run's Rerun recording: the dashboard process started beside the run, never inside it.

Every run records ``runs/<run-id>/recording.rrd`` unless ``--no-recording``; ``--save``
changes where, and ``--serve`` (the web viewer on localhost, kept serving after the run
until Ctrl-C), ``--spawn`` (a native viewer) and ``--url`` (a running viewer) add a live
view, the options of every command that records (`cell.cli.options`). The recorder is
`cell.dashboard`'s own process, a subscriber of the controller's events and the devices'
state like any other, so a slow or absent viewer costs the control loop nothing. It is
started and confirmed subscribed before the first event of the run, and asked to flush and
close after the last.
"""

from __future__ import annotations

import dataclasses
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from cell.dashboard.sinks import Sinks

RECORDING_NAME = "recording.rrd"
READY_TIMEOUT_S = 30.0  # s; a loaded host takes seconds to load Rerun and open the bus
FINISH_TIMEOUT_S = 15.0


class Recorder(Protocol):
    def wait_ready(self, timeout_s: float, bus: Any | None = None) -> None: ...

    def finish(self, timeout_s: float) -> int: ...


def finish_recording(recorder: Recorder | None) -> str | None:
    """Flush and close the recording; a line saying what went wrong, or None."""
    if recorder is None:
        return None
    try:
        recorder.finish(FINISH_TIMEOUT_S)
    except Exception as exc:  # the run is done and journalled; the recording is extra
        return f"the recording did not close cleanly: {exc}"
    return None


@dataclass(frozen=True)
class RecordingOptions:
    """What ``--save``, ``--serve``, ``--spawn``, ``--url`` and ``--no-recording`` ask for."""

    sinks: Sinks | None = None
    off: bool = False

    @property
    def serve(self) -> bool:
        return self.sinks is not None and self.sinks.serve

    def wanted(self) -> bool:
        return not self.off or (self.sinks is not None and self.sinks.live)


def start_recording(
    options: RecordingOptions,
    *,
    endpoints: list[str],
    cell_id: str,
    run_dir: Path,
    run_id: str,
    cell_file: Path | None = None,
    bus: Any | None = None,
    keys: Path | None = None,
) -> tuple[Any | None, list[str]]:
    """The running recorder (or None) and lines saying where the recording goes.

    Over TLS the recorder presents the dashboard's identity from the cell's ``keys``.

    A recorder that cannot start costs the run its recording, not the run: a line says so.
    The lines name every viewer's address as the recorder has opened it (the web viewer's
    URL with ``--serve``).
    """
    if not options.wanted():
        return None, ["recording off (--no-recording)"]
    if not endpoints:
        return None, ["no recording: this cell is not reached through a bus"]
    from cell.dashboard import RecorderError, Sinks, start_recorder
    from cell.dashboard.recorder import READY

    sinks = options.sinks or Sinks()
    save = None if options.off else (sinks.save or run_dir / RECORDING_NAME)
    sinks = dataclasses.replace(sinks, save=save)
    recorder = None
    try:
        recorder = start_recorder(
            endpoints,
            cell_id,
            sinks,
            run_id=run_id,
            cell_file=cell_file,
            bus_args=["--keys", str(keys)] if keys is not None else [],
        )
        recorder.wait_ready(READY_TIMEOUT_S, bus=bus)  # our bus sees it: no event is missed
    except (RecorderError, OSError) as exc:
        if recorder is not None and recorder.running:  # none runs behind "no recording"
            recorder.process.kill()
            recorder.process.wait()
        return None, [f"warning: no recording, the recorder did not start: {exc}"]
    lines = [] if save is not None else ["not saving the recording"]
    prefix = "cell dashboard: "
    lines += [
        line.removeprefix(prefix)
        for line in recorder.output
        if line.startswith(prefix) and not line.startswith(READY)
    ]
    return recorder, lines


def serve_until_interrupted(recorder: Any | None, say: Callable[[str], None]) -> None:
    """Keep the recorder's web viewer up after the run, until Ctrl-C (or SIGTERM).

    The run is over and journalled; the served recording stays for the operator to look at.
    """
    if recorder is None or not recorder.running:
        return
    stop = threading.Event()
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            handlers[signum] = signal.signal(signum, lambda *_: stop.set())
    say("the web viewer keeps serving this run's recording: press Ctrl-C to stop it")
    try:
        while not stop.wait(0.2) and recorder.running:
            pass
    finally:
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
