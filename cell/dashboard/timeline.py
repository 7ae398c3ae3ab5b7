"""The task timeline: what the run is doing, as log lines and as a status page.

`RunTimeline` follows the controller's events and the devices' presence. Each
``on_*`` call returns the lines to add to the task log; `status_markdown`
renders the run's task table with the current task highlighted, for a
`TextDocument`. It holds no Rerun objects, so it is tested on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from cell import protocol as p

__all__ = ["LogLine", "RunTimeline", "TaskRow"]

Level = Literal["DEBUG", "INFO", "WARN", "ERROR"]


@dataclass(frozen=True)
class LogLine:
    """One entry of the log: which log (``tasks`` or ``devices``), Rerun level, text."""

    log: Literal["tasks", "devices"]
    level: Level
    text: str


@dataclass
class TaskRow:
    id: str
    kind: str = ""
    subject: str | None = None
    summary: str = ""
    status: Literal["pending", "running", "done", "failed"] = "pending"
    duration_s: float | None = None
    iterations: int = 0
    corrections: int | None = None
    eps_p_m: float | None = None
    eps_r_rad: float | None = None
    failure: str = ""


def _um(value_m: float) -> str:
    return f"{value_m * 1e6:.1f} µm"


def _urad(value_rad: float) -> str:
    return f"{value_rad * 1e6:.0f} µrad"


def _cell(text: str) -> str:
    """Text safe inside a markdown table cell."""
    return " ".join(text.split()).replace("|", "\\|")


@dataclass
class RunTimeline:
    """The run as the controller's events tell it, plus device presence and the e-stop."""

    run_id: str | None = None
    task_file: str = ""
    status: str = "waiting for a run"
    tasks: dict[str, TaskRow] = field(default_factory=dict)
    current: str | None = None
    devices: dict[str, str] = field(default_factory=dict)
    estop: str | None = None
    beam: str = ""

    # -- controller events ----------------------------------------------------------------
    def on_event(self, event: p.ControllerEventModel | p.UnknownEvent) -> list[LogLine]:
        """Update from one controller event; the lines to log (none for a plain iteration)."""
        match event:
            case p.RunStarted():
                return self._run_started(event)
            case p.RunFinished():
                return self._run_finished(event)
            case p.TaskStarted():
                row = self._row(event.task_id)
                row.kind = row.kind or event.task_kind
                row.status, self.current = "running", event.task_id
                about = f" ({row.subject})" if row.subject else ""
                return [LogLine("tasks", "INFO", f"▶ {event.task_id} {row.kind}{about} started")]
            case p.TaskFinished():
                row = self._row(event.task_id)
                row.status, row.duration_s = "done", event.duration_s
                row.corrections = event.iterations  # as the report counts: moves commanded
                if self.current == event.task_id:
                    self.current = None
                text = f"✓ {event.task_id} finished in {event.duration_s:.1f} s"
                if row.iterations:
                    text += f" after {row.iterations} iteration(s), {self._residual(row)}"
                return [LogLine("tasks", "INFO", text)]
            case p.TaskFailed():
                row = self._row(event.task_id)
                row.status, row.failure = "failed", f"{event.code}: {event.reason}"
                if self.current == event.task_id:
                    self.current = None
                return [LogLine("tasks", "ERROR", f"✗ {event.task_id} failed: {row.failure}")]
            case p.CompensationIteration():
                row = self._row(event.task_id)
                row.iterations = max(row.iterations, event.iteration + 1)
                row.eps_p_m, row.eps_r_rad = event.eps_p_m, event.eps_r_rad
                return []
            case p.PoseSaved():
                residual = ""
                if event.residual_position_m is not None:
                    residual = f", residual {_um(event.residual_position_m)}"
                if event.residual_rotation_rad is not None:
                    residual += f" / {_urad(event.residual_rotation_rad)}"
                text = f"saved {event.kind} {event.name}{residual}"
                return [LogLine("tasks", "INFO", text)]
            case p.HoleDrilled():
                text = f"hole {event.hole} drilled, {_um(event.error_m)} from its planned centre"
                return [LogLine("tasks", "INFO", text)]
            case p.DeviceFault():
                what = "refused" if event.code == p.ErrorCode.INTERLOCK else "fault"
                text = f"{event.device} {what} ({event.code}): {event.reason}"
                return [LogLine("devices", "ERROR", text)]
            case p.DeviationSample():
                return []
            case p.PathDeviation():
                mean = np.linalg.norm(np.mean(np.asarray(event.error_m), axis=0))
                text = (
                    f"{event.task_id}: path error {mean * 1e3:.3f} mm (mean vector) over "
                    f"{event.arc_m[-1] * 1e3:.0f} mm, correction {event.correction_pass}"
                    if event.arc_m
                    else f"{event.task_id}: no path error measured"
                )
                return [LogLine("tasks", "INFO", text)]
            case p.UnknownEvent():
                return [LogLine("tasks", "DEBUG", f"unknown controller event: {event.body}")]
        return []  # pragma: no cover - the match above is exhaustive

    def _row(self, task_id: str) -> TaskRow:
        row = self.tasks.get(task_id)
        if row is None:
            row = self.tasks[task_id] = TaskRow(task_id)
        return row

    @staticmethod
    def _residual(row: TaskRow) -> str:
        if row.eps_p_m is None or row.eps_r_rad is None:
            return "no residual"
        return f"ε_p {_um(row.eps_p_m)}, ε_r {_urad(row.eps_r_rad)}"

    def _run_started(self, event: p.RunStarted) -> list[LogLine]:
        self.run_id, self.task_file, self.status = event.run_id, event.task_file, "running"
        self.current = None
        self.tasks = {
            t.id: TaskRow(
                t.id,
                kind=t.kind,
                subject=t.subject,
                summary=t.summary,
                status="done" if i < event.first_task else "pending",  # a resumed run's
            )
            for i, t in enumerate(event.tasks)
        }
        where = f" ({event.task_file})" if event.task_file else ""
        sim = ", simulated cell" if event.simulated else ""
        resumed = f", resumed at task {event.first_task + 1}" if event.first_task else ""
        text = (
            f"run {event.run_id}{where} started: {len(event.tasks)} task(s){resumed}, "
            f"calibration {event.calibration}{sim}"
        )
        return [LogLine("tasks", "INFO", text)]

    def _run_finished(self, event: p.RunFinished) -> list[LogLine]:
        self.status, self.current = event.status, None
        level: Level = "INFO" if event.status == "completed" else "ERROR"
        text = f"run {event.run_id} {event.status}"
        if event.reason:
            text += f": {event.reason}"
        if event.report:
            text += f" (report {event.report})"
        return [LogLine("tasks", level, text)]

    # -- devices ----------------------------------------------------------------------------
    def on_presence(self, device: p.DeviceId, appeared: bool) -> list[LogLine]:
        name = str(device)
        self.devices[name] = "online" if appeared else "lost"
        if appeared:
            return [LogLine("devices", "INFO", f"{name} is on the bus")]
        return [LogLine("devices", "WARN", f"{name} left the bus (its liveliness token vanished)")]

    def on_device_event(self, device: str, event: p.DeviceEvent) -> list[LogLine]:
        levels: dict[str, Level] = {"info": "INFO", "warning": "WARN", "fault": "ERROR"}
        level = levels[event.level]
        code = f" ({event.code})" if event.code else ""
        return [LogLine("devices", level, f"{device}{code}: {event.text}")]

    def on_estop(self, estop: p.EStop) -> list[LogLine]:
        if estop.active:
            self.estop = f"{estop.source}: {estop.reason}" if estop.reason else estop.source
            return [LogLine("devices", "ERROR", f"E-STOP by {self.estop}")]
        was, self.estop = self.estop, None
        return [LogLine("devices", "INFO", f"e-stop cleared by {estop.source}")] if was else []

    def on_beam(self, tracker: str, status: str, target: str) -> list[LogLine]:
        """The tracker's status changed (ok, beam_broken, ...)."""
        before, self.beam = self.beam, status
        if status == before:
            return []
        if status == "ok":
            if not before:
                return []
            return [LogLine("devices", "INFO", f"{tracker} has {target} again")]
        return [LogLine("devices", "WARN", f"{tracker}: {status.replace('_', ' ')} ({target})")]

    # -- the status page --------------------------------------------------------------------
    def status_markdown(self) -> str:
        """The run, its tasks (the current one in bold with ▶) and the devices, as markdown."""
        title = f"Run `{self.run_id}`" if self.run_id else "No run yet"
        lines = [f"### {title}: {self.status}"]
        if self.estop:
            lines.append(f"**E-STOP active: {_cell(self.estop)}**")
        if self.beam and self.beam != "ok":
            lines.append(f"**Tracker: {self.beam.replace('_', ' ')}**")
        if self.tasks:
            lines += ["", "| | task | kind | on | result |", "|---|---|---|---|---|"]
            for row in self.tasks.values():
                lines.append(self._task_line(row))
        if self.task_file:
            lines += ["", f"Task file `{self.task_file}`"]
        if self.devices:
            states = ", ".join(f"{name} {state}" for name, state in sorted(self.devices.items()))
            lines += ["", f"Devices: {states}"]
        return "\n".join(lines) + "\n"

    def _task_line(self, row: TaskRow) -> str:
        mark = {"pending": "·", "running": "▶", "done": "✓", "failed": "✗"}[row.status]
        result = ""
        if row.status == "running" and row.iterations:
            result = f"iteration {row.iterations}: {self._residual(row)}"
        elif row.status == "running":
            result = "running"
        elif row.status == "done" and row.duration_s is None:
            result = "done before the run was resumed"
        elif row.status == "done":
            result = f"{row.duration_s or 0.0:.1f} s"
            if row.corrections is not None:
                plural = "" if row.corrections == 1 else "s"
                result += f", {row.corrections} correction{plural}, {self._residual(row)}"
            elif row.iterations:
                result += f", {row.iterations} it., {self._residual(row)}"
        elif row.status == "failed":
            result = row.failure
        cells = [mark, row.id, row.kind, row.subject or "", result]
        if row.status == "running":
            cells = [f"**{c}**" if c else c for c in cells]
        return "| " + " | ".join(_cell(c) for c in cells) + " |"
