"""The run on a terminal (`cell.controller.progress.Progress`), as the operator sees it."""

from __future__ import annotations

import io
import re

from rich.console import Console

from cell.controller.progress import Progress
from cell.pose_model import PoseModel
from cell.protocol import (
    CompensationIteration,
    ControllerNote,
    DeviceFault,
    RunStarted,
    RunTask,
    TaskStarted,
)

POSE = PoseModel(position_m=(1.0, 2.0, 3.0))
TASKS = (
    RunTask(id="reflector", kind="message", summary="Mount the reflector on c2."),
    RunTask(id="to-a", kind="move", summary="c2 → a"),
    RunTask(id="to-b", kind="move", summary="c2 → b, compensated"),
)


def screen(output: str) -> list[str]:
    """What a terminal shows after ``output``: lines, cursor up (ESC[1A), erase line (ESC[2K)."""
    lines, row = [""], 0
    for token in re.split(r"(\x1b\[[0-9;?]*[A-Za-z]|\n|\r)", output):
        if token == "\n":
            row += 1
            lines += [""] * (row + 1 - len(lines))
        elif token == "\x1b[1A":
            row = max(row - 1, 0)
        elif token == "\x1b[2K":
            lines[row] = ""
        elif token and not token.startswith("\x1b") and token != "\r":
            lines[row] += token
    return [line for line in lines if line.strip()]


def terminal() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, force_terminal=True, width=100, color_system=None), out


def shown(progress: Progress) -> str:
    console = Console(record=True, width=100, file=io.StringIO())
    console.print(progress._render())
    return console.export_text()


def started(first_task: int = 0) -> RunStarted:
    return RunStarted(t_s=0.0, run_id="r-1", tasks=TASKS, T_world_base=POSE, first_task=first_task)


def iteration(index: int) -> CompensationIteration:
    return CompensationIteration(
        t_s=1.0, run_id="r-1", task_id="to-b", task_index=2, point="c2", iteration=index,
        B=POSE, L=POSE, R=POSE, S=POSE, V=POSE, eps_p_m=1e-4, eps_r_rad=1e-4,
        within_tolerance=False,
    )  # fmt: skip


def test_an_operator_prompt_is_asked_under_the_task_list() -> None:
    console, out = terminal()
    with Progress(console, live=True) as progress:
        progress.publish(started())
        with progress.paused():
            console.print("operator: Mount the reflector on c2.")
            asked = screen(out.getvalue())
    assert asked[-1] == "operator: Mount the reflector on c2."
    assert any("c2 → b, compensated" in line for line in asked[:-1])  # the list, above it


def test_a_note_goes_once_the_run_moves_on_and_a_fault_once_the_next_task_starts() -> None:
    progress = Progress(Console(file=io.StringIO()), live=False)
    progress.publish(started())
    progress.publish(
        TaskStarted(t_s=0.0, run_id="r-1", task_id="to-b", task_kind="move", task_index=2)
    )
    note = "the tracker is acquiring the reflector; waiting up to 10 s"
    progress.publish(ControllerNote(t_s=1.0, run_id="r-1", text=note, task_index=2))
    progress.publish(
        DeviceFault(t_s=1.0, run_id="r-1", device="tracker/t1", code="beam_broken", reason="x")
    )
    assert note in shown(progress)
    progress.publish(iteration(0))
    assert note not in shown(progress)
    assert "tracker/t1 beam_broken: x" in shown(progress)
    progress.publish(
        TaskStarted(t_s=2.0, run_id="r-1", task_id="to-b", task_kind="move", task_index=2)
    )
    assert "tracker/t1" not in shown(progress)


def test_a_resumed_run_shows_the_tasks_done_before_as_done() -> None:
    progress = Progress(Console(file=io.StringIO()), live=False)
    progress.publish(started(first_task=2))
    rows = [line for line in shown(progress).splitlines() if "move" in line or "message" in line]
    assert [row.split()[0] for row in rows] == ["✓", "✓", "·"]
