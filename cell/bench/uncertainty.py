"""U(P) at the planned poses of task files: what the tracker can decide at each compensated
task, as `cell validate` works it out (the cell description's tracker, the nominal chain)."""

from __future__ import annotations

from pathlib import Path

from cell import taskxml
from cell.celldesc import load_cell
from cell.reachability import default_inverse_kinematics
from cell.tasks.checks import Environment, walk_sequence

__all__ = ["main"]

SHIPPED = ("tasks/hexapod.xml", "tasks/drill.xml", "tasks/full-cell.xml")


def main(files: list[Path] | None = None, cell_file: Path | None = None) -> None:
    """Print the table of every compensated task of ``files`` (default: the shipped ones)."""
    from rich.console import Console
    from rich.table import Table

    cell = load_cell(cell_file)
    environment = Environment.for_cell(cell, None, default_inverse_kinematics(cell))
    table = Table(
        title=f"U(P) at the planned poses, k = 2 (cell {cell.id!r}, tracker {cell.tracker.model})",
        caption="U: the expanded uncertainty of one window's measurement at P, worst direction, "
        "bias included; U_rep: its part that varies between windows; a: the task's tolerance",
    )
    for column in ("file:line", "task", "where", "P", "range m", "lever mm", "window s"):
        table.add_column(
            column, justify="left" if column in ("file:line", "task", "where", "P") else "right"
        )
    for column in ("U µm", "U_rep µm", "a_p µm", "U µrad", "U_rep µrad", "a_r µrad", "rule"):
        table.add_column(column, justify="right")
    for file in files or [Path(f) for f in SHIPPED]:
        sequence = taskxml.load(file, environment=environment)
        for found in walk_sequence(sequence, environment).uncertainties:
            u, task = found.uncertainty, found.task
            table.add_row(
                f"{file}:{task.sourceline}",
                task.label,
                found.where,
                found.point,
                f"{u.range_m:.2f}",
                f"{u.lever_m * 1e3:.0f}",
                f"{u.window_s:g}",
                f"{u.position_m * 1e6:.1f}",
                f"{u.repeat_position_m * 1e6:.1f}",
                f"{task.position_tolerance_m * 1e6:.0f}",
                f"{(u.rotation_rad or 0.0) * 1e6:.0f}",
                f"{(u.repeat_rotation_rad or 0.0) * 1e6:.0f}",
                f"{task.rotation_tolerance_rad * 1e6:.0f}",
                task.decision_rule,
            )
    Console(width=180).print(table)
