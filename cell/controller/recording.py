"""The run's Rerun recording: the dashboard process started beside the run, never inside it.

Every run records ``runs/<run-id>/recording.rrd`` unless ``--no-recording``; ``--rerun``
changes where (``save=PATH``) or adds a live viewer (``serve`` for the web viewer on
localhost, ``spawn`` for a native one). The recorder is `cell.dashboard`'s own process,
a subscriber of the controller's events and the devices' state like any other, so a slow
or absent viewer costs the control loop nothing. It is started and confirmed subscribed
before the first event of the run, and asked to flush and close after the last.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

RECORDING_NAME = "recording.rrd"
READY_TIMEOUT_S = 15.0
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
    """What ``--rerun`` and ``--no-recording`` ask for."""

    save: Path | None = None
    serve: bool = False
    spawn: bool = False
    off: bool = False

    @classmethod
    def parse(cls, rerun: str | None, no_recording: bool) -> RecordingOptions:
        """``--rerun serve | spawn | save=PATH``; raises `ValueError` naming the choices."""
        if rerun is None:
            return cls(off=no_recording)
        mode, sep, value = rerun.partition("=")
        if not sep:
            mode, sep, value = rerun.partition(":")
        if mode == "save" and value:
            return cls(save=Path(value), off=False)
        if mode in ("serve", "spawn") and not value:
            return cls(serve=mode == "serve", spawn=mode == "spawn", off=no_recording)
        raise ValueError(
            f"--rerun {rerun!r}: use serve (web viewer on localhost), spawn (native viewer) "
            "or save=PATH (an .rrd file)"
        )

    def wanted(self) -> bool:
        return not self.off or self.serve or self.spawn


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
) -> tuple[Any | None, str]:
    """The running recorder (or None) and a line saying what happens to the recording.

    Over TLS the recorder presents the dashboard's identity from the cell's ``keys``.

    A recorder that cannot start costs the run its recording, not the run: the line says so.
    """
    if not options.wanted():
        return None, "recording off (--no-recording)"
    if not endpoints:
        return None, "no recording: this cell is not reached through a bus"
    from cell.dashboard import RecorderError, start_recorder

    save = None if options.off else (options.save or run_dir / RECORDING_NAME)
    recorder = None
    try:
        recorder = start_recorder(
            endpoints,
            cell_id,
            save=save,
            serve=options.serve,
            spawn=options.spawn,
            run_id=run_id,
            cell_file=cell_file,
            bus_args=["--keys", str(keys)] if keys is not None else [],
        )
        recorder.wait_ready(READY_TIMEOUT_S, bus=bus)  # our bus sees it: no event is missed
    except (RecorderError, OSError) as exc:
        if recorder is not None and recorder.running:  # none runs behind "no recording"
            recorder.process.kill()
            recorder.process.wait()
        return None, f"warning: no recording, the recorder did not start: {exc}"
    viewers = [v for v, on in (("web viewer", options.serve), ("viewer", options.spawn)) if on]
    where = f"recording to {save}" if save else "not saving the recording"
    return recorder, where + (f", live in the {viewers[0]}" if viewers else "")
