"""Where the recording goes: an .rrd file, a served web viewer, a native viewer, or several.

Every command that records takes the same options for them (`cell.cli.options`):
``--save PATH``, ``--serve``, ``--spawn`` and ``--url URL``. Rerun's own scripts
choose one sink each; the dashboard tees to all that are asked for at once
(`rr.set_sinks`), so an operator can watch in a browser while the run is also saved.
"""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

__all__ = ["SinkError", "Sinks", "close_recording", "open_recording"]

APPLICATION_ID = "cell"
FILE_FLUSH_TICK = timedelta(seconds=2)
"""How long a recording only to a file gathers rows into one chunk (Rerun's default: 0.2 s)."""


class SinkError(RuntimeError):
    """A sink that cannot be opened; the message says which and what to do."""


@dataclass(frozen=True)
class Sinks:
    """Which outputs to open. ``url`` is the gRPC URL of a running viewer to stream to."""

    save: Path | None = None
    serve: bool = False
    spawn: bool = False
    url: str | None = None
    bind: str = "127.0.0.1"
    grpc_port: int = 9876
    web_port: int = 9090

    @property
    def any(self) -> bool:
        return self.save is not None or self.live

    @property
    def live(self) -> bool:
        """Whether a viewer watches: served, spawned or streamed to."""
        return self.serve or self.spawn or self.url is not None

    def arguments(self) -> list[str]:
        """The same sinks as options of ``cell dashboard`` (`cell.cli.options`)."""
        args = ["--save", str(self.save)] if self.save is not None else []
        args += ["--serve"] if self.serve else []
        args += ["--spawn"] if self.spawn else []
        args += ["--url", self.url] if self.url is not None else []
        return [
            *args,
            *("--bind", self.bind, "--grpc-port", str(self.grpc_port)),
            *("--web-port", str(self.web_port)),
        ]

    def check(self) -> None:
        """Refuse what cannot work before anything is opened."""
        if not self.any:
            raise SinkError("no Rerun sink: give --save PATH, --serve, --spawn or --url URL")
        if self.save is not None and not Path(self.save).parent.is_dir():
            raise SinkError(
                f"cannot save the recording to {self.save}: {Path(self.save).parent} "
                "is not a folder"
            )
        headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        if self.spawn and sys.platform.startswith("linux") and headless:
            raise SinkError(
                "--spawn needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); "
                "use --serve and a browser instead"
            )

    @property
    def served_grpc_url(self) -> str:
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind
        return f"rerun+http://{host}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        return f"http://localhost:{self.web_port}/?url={self.served_grpc_url}"


def open_recording(
    sinks: Sinks,
    blueprint: rrb.Blueprint,
    *,
    recording_id: str | None = None,
    recording_name: str | None = None,
) -> tuple[rr.RecordingStream, list[str]]:
    """A recording teed to every sink asked for, and lines saying where to look.

    With ``serve``, a gRPC server on ``bind:grpc_port`` keeps the recording for
    viewers that connect late, and the bundled web viewer is served on
    ``web_port`` (localhost only by default; offline, no internet needed).
    ``spawn`` starts the native viewer (it needs a display).
    """
    import rerun as rr  # here, not above: choosing sinks needs no Rerun

    sinks.check()
    live = sinks.live
    # A file alone has no viewer waiting: bigger chunks make a smaller file (schema per chunk).
    batching = None if live else rr.ChunkBatcherConfig(flush_tick=FILE_FLUSH_TICK)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, batcher_config=batching)
    if recording_name:
        rec.send_recording_name(recording_name)
    outputs: list[rr.LogSinkLike] = []
    where: list[str] = []
    if sinks.save is not None:
        path = Path(sinks.save)
        outputs.append(rr.FileSink(str(path)))
        where.append(f"recording to {path}")
    if sinks.serve:
        try:
            outputs.append(rr.GrpcServerSink(sinks.bind, sinks.grpc_port))
        except Exception as exc:  # the port is taken, the address is not local, ...
            raise SinkError(
                f"cannot serve the recording on {sinks.bind}:{sinks.grpc_port}: {exc}; "
                "choose another --grpc-port"
            ) from exc
    if sinks.spawn:
        port = sinks.grpc_port + (1 if sinks.serve else 0)
        viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        try:
            rr.spawn(port=port, connect=False, recording=rec, executable_path=viewer)
        except Exception as exc:
            raise SinkError(f"cannot start the native Rerun viewer ({viewer}): {exc}") from exc
        outputs.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
        where.append(f"native viewer on port {port}")
    if sinks.url is not None:
        outputs.append(rr.GrpcSink(sinks.url))
        where.append(f"streaming to the viewer at {sinks.url}")
    try:
        rec.set_sinks(*outputs, default_blueprint=blueprint)
    except Exception as exc:
        raise SinkError(
            f"cannot open the Rerun sinks ({', '.join(where) or 'server'}): {exc}"
        ) from exc
    if sinks.serve:
        try:
            rr.serve_web_viewer(
                web_port=sinks.web_port, open_browser=False, connect_to=sinks.served_grpc_url
            )
        except Exception as exc:
            raise SinkError(
                f"cannot serve the web viewer on port {sinks.web_port}: {exc}; "
                "choose another --web-port"
            ) from exc
        where.append(f"web viewer at {sinks.web_url}")
    return rec, where


def close_recording(rec: rr.RecordingStream, timeout_s: float = 10.0) -> None:
    """Flush everything to the sinks and close them (an .rrd file gets its footer)."""
    rec.flush(timeout_sec=timeout_s)
    rec.disconnect()
