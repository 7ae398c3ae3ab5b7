"""Disks fill up (issue 15): before a run, during a run, under a recording.

Each test mounts a small tmpfs of its own (root only) and unmounts it afterwards.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.controller.disk import RecordingGuard, free_bytes
from cell.protocol import RunFinished, TaskFailed, TaskFinished
from cell.report import read_report
from cell.store import Store
from tests.controller.harness import TASKS, Cell

ROOT = Path(__file__).resolve().parents[2]
HEXAPOD = TASKS / "hexapod.xml"


def mount_tmpfs(where: Path, size: str) -> Iterator[Path]:
    if sys.platform != "linux" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a tmpfs of its own needs Linux and root")
    where.mkdir(parents=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], check=True)
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.fixture
def small_disk(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Path]:
    yield from mount_tmpfs(tmp_path / "disk", request.param)


def fill(disk: Path, leave_bytes: int = 0) -> None:
    """Take every free byte of ``disk`` but ``leave_bytes``."""
    free = free_bytes(disk) - leave_bytes
    if free > 0:
        with open(disk / "filler", "ab") as out:
            os.posix_fallocate(out.fileno(), out.tell(), free)


@pytest.mark.parametrize("free", [700_000, 200_000])
@pytest.mark.parametrize("small_disk", ["2m"], indirect=True)
def test_a_run_without_room_for_its_journal_is_refused_before_anything_connects(
    small_disk: Path, free: int
) -> None:
    fill(small_disk, leave_bytes=free)
    assert free_bytes(small_disk) <= free
    result = subprocess.run(
        [sys.executable, "-m", "cell", "execute", str(HEXAPOD), "--yes", "--no-sim",
         "--runs-dir", str(small_disk / "runs")],
        cwd=small_disk, capture_output=True, text=True, timeout=120,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )  # fmt: skip
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert "free on the disk that holds it; a run needs" in result.stderr
    assert "nothing was run" in result.stderr
    assert not (small_disk / "runs").exists()


@pytest.mark.parametrize("small_disk", ["40m"], indirect=True)
def test_a_disk_that_fills_up_mid_run_ends_it_journalled_and_reported(small_disk: Path) -> None:
    cell = Cell(small_disk / "runs")
    filled: list[bool] = []

    def fill_after_the_first_task(event: object) -> None:
        if isinstance(event, TaskFinished) and not filled:
            filled.append(True)
            fill(small_disk)

    cell.recorder.hooks.append(fill_after_the_first_task)
    try:
        result = cell.run(cell.load(HEXAPOD))
    finally:
        cell.close()
    assert filled
    report = result.report
    assert report.status == "failed"
    assert "is full" in (report.error or "")
    assert result.report_written
    assert read_report(result.report_path).status == "failed"
    with Store.open(small_disk / "runs", create=False) as store:  # the journal is closed
        run = store.run(report.run_id)
        assert run.status == "failed"
        assert run.finished_at is not None
        assert store.integrity_check() == "ok"
    assert cell.recorder.of(TaskFailed)
    [finished] = cell.recorder.of(RunFinished)
    assert finished.status == "failed"  # type: ignore[attr-defined]
    assert finished.report == f"{report.run_id}/report.json"  # type: ignore[attr-defined]
    assert not cell.clients.robot.state().moving


@pytest.mark.parametrize("small_disk", ["8m"], indirect=True)
def test_a_recording_that_would_take_the_journals_room_is_dropped(small_disk: Path) -> None:
    recording = small_disk / "recording.rrd"
    recording.write_bytes(b"x" * 1000)
    stopped: list[bool] = []
    warnings: list[str] = []
    guard = RecordingGuard(
        recording, lambda: stopped.append(True), warnings.append, floor_bytes=4 << 20
    )
    try:
        fill(small_disk, leave_bytes=1 << 20)
        deadline = time.monotonic() + 10.0
        while not warnings and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        guard.close()
    assert stopped == [True]
    assert not recording.exists()
    [warning] = warnings
    assert "the recording was dropped" in warning
    assert "the run goes on without it" in warning


def test_the_runs_folder_and_the_store_are_for_the_operators_only(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        with Store.open(tmp_path / "runs") as store:
            run_id = store.start_run(
                "x.xml", "0" * 64, cell_id="lab", simulation=True, task_count=0
            )
            store.finish_run(run_id, "completed")
    finally:
        os.umask(previous)
    mode = lambda path: path.stat().st_mode & 0o777  # noqa: E731
    assert mode(tmp_path / "runs") == 0o750
    assert mode(tmp_path / "runs" / run_id) == 0o750
    for name in ("cell.sqlite", "cell.sqlite-wal", "cell.sqlite-shm"):
        path = tmp_path / "runs" / name
        if path.exists():
            assert mode(path) == 0o640, name
