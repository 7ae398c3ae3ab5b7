"""cell.store: calibrations for later runs, the run journal, resume, and survival of kill -9."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from cell.compensation import CompensationLoop, Iteration, LoopConfig
from cell.geometry import Pose
from cell.store import ResumeRefusedError, Store, StoreError, new_run_id

ROOT = Path(__file__).resolve().parent.parent
SHA = "ab" * 32


@pytest.fixture
def store(tmp_path: Path) -> Store:
    with Store.open(tmp_path / "runs") as opened:
        yield opened  # type: ignore[misc]


def _step() -> Iteration:
    return CompensationLoop(Pose.identity()).update(Pose.identity(), Pose.identity(), 0.0)


def start(store: Store, tasks: int = 3, sha: str = SHA) -> str:
    return store.start_run(
        "tasks/hexapod.xml", sha, cell_id="lab", simulation=True, task_count=tasks
    )


def test_store_is_wal_with_full_synchronous(store: Store) -> None:
    other = sqlite3.connect(store.path)
    try:
        assert other.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        other.close()
    assert store._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert store.integrity_check() == "ok"
    assert store.path == store.runs_dir / "cell.sqlite"


def test_calibrations_and_locations_latest_by_name(store: Store) -> None:
    run = start(store)
    rng = np.random.default_rng(0)
    first = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
    second = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
    store.save_calibration("T_world_base", first, residual_position_m=1e-4)
    saved = store.save_calibration(
        "T_world_base",
        second,
        residual_position_m=4e-5,
        residual_rotation_rad=2e-5,
        run_id=run,
        task_index=1,
        detail={"pairs": 24, "method": "co-optimisation"},
    )
    store.save_calibration("T_flange_c2", first, run_id=run)
    store.save_location("hexapod-1.as-found", first, run_id=run, task_index=0)
    latest = store.latest_calibration("T_world_base")
    assert latest is not None
    assert latest.id == saved.id
    assert latest.pose.isclose(second, atol_m=1e-12, atol_rad=1e-12)
    assert (latest.run_id, latest.task_index, latest.residual_position_m) == (run, 1, 4e-5)
    assert latest.detail == {"pairs": 24, "method": "co-optimisation"}
    assert latest.created_at.tzinfo is not None
    assert store.latest_calibration("T_flange_c1") is None
    assert set(store.latest_all("calibration")) == {"T_world_base", "T_flange_c2"}
    assert store.latest_all("calibration")["T_world_base"].id == saved.id
    assert set(store.latest_all("location")) == {"hexapod-1.as-found"}
    assert store.latest_location("T_world_base") is None  # kinds do not mix


def test_journal_of_a_run(store: Store) -> None:
    run = start(store, tasks=2)
    assert store.run(run).status == "running"
    assert store.run_dir(run).is_dir()
    assert store.start_task(run, 0, type="message", task_id="m", sourceline=15) == 1
    store.record_acknowledgement(run, 0, "Mount the reflector", by="auto", accepted=True)
    store.finish_task(run, 0, "completed")
    store.start_task(run, 1, type="adjust", task_id="adj", sourceline=30)
    # a real loop: the robot misses by a fixed world-side offset E, so L = E·R (thesis 4.1)
    B = Pose.from_euler_zyx([3.9, -0.6, 0.7], 0.01, 0.0, 0.0)
    E = Pose.from_euler_zyx([3e-3, -1e-4, 2e-4], 2e-4, 0.0, 0.0)
    loop = CompensationLoop(B, LoopConfig(max_step_position_m=1e-3))
    R = B
    journalled = []
    for k in range(3):
        L = E @ R
        step = loop.update(measured=L, reported=R, elapsed_s=float(k))
        store.record_iteration(run, 1, step, measured=L, reported=R)
        journalled.append(step)
        R = step.steer if step.steer is not None else R
    store.record_fault(run, "tracker/t1", "beam_broken", "line of sight lost", task_index=1)
    store.finish_task(
        run, 1, "failed", error="no measurement within 2.0 s", result={"iterations": 3}
    )
    store.finish_run(run, "failed", error="adjust 'adj' failed")
    record = store.run(run)
    assert (record.status, record.error, record.task_count) == ("failed", "adjust 'adj' failed", 2)
    assert record.finished_at is not None
    assert record.finished_at >= record.started_at
    tasks = store.tasks(run)
    assert [(t.task_index, t.type, t.status, t.sourceline) for t in tasks] == [
        (0, "message", "completed", 15),
        (1, "adjust", "failed", 30),
    ]
    assert tasks[1].result == {"iterations": 3}
    steps = store.iterations(run, 1)
    assert [s.iteration for s in steps] == [i.index for i in journalled]
    for stored, step in zip(steps, journalled, strict=True):
        assert stored.V.isclose(step.error, atol_m=1e-12, atol_rad=1e-12)
        assert (stored.S is None) == (step.steer is None)
        assert stored.eps_p_m == step.position_error_m
        assert stored.eps_r_rad == step.rotation_error_rad
        assert stored.saturated_position == step.position_saturated
        assert stored.status == step.status.value
    assert steps[0].saturated_position  # a 3 mm error against a 1 mm step limit
    assert steps[0].L is not None
    assert steps[0].R is not None
    [fault] = store.faults(run)
    assert (fault.device, fault.code, fault.task_index) == ("tracker/t1", "beam_broken", 1)
    [ack] = store.acknowledgements(run)
    assert (ack.text, ack.by, ack.accepted) == ("Mount the reflector", "auto", True)


def test_events_out_of_order_are_refused(store: Store) -> None:
    run = start(store)
    with pytest.raises(StoreError, match="task 0 is not running"):
        store.finish_task(run, 0, "completed")
    with pytest.raises(StoreError, match="task 0 is not running"):
        store.record_iteration(run, 0, _step())
    store.finish_run(run, "aborted")
    with pytest.raises(StoreError, match="is not running, so it cannot finish"):
        store.finish_run(run, "completed")
    with pytest.raises(ValueError, match="final status"):
        store.finish_run(run, "running")


def test_the_schema_refuses_a_half_written_task(store: Store) -> None:
    run = start(store)
    store.start_task(run, 0, type="probe")
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        store._db.execute("UPDATE tasks SET status = 'completed' WHERE run_id = ?", (run,))
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        store._db.execute("UPDATE tasks SET finished_at = 1.0 WHERE run_id = ?", (run,))


def test_resume_from_the_first_unfinished_task(store: Store) -> None:
    run = start(store, tasks=3)
    store.start_task(run, 0, type="probe")
    store.finish_task(run, 0, "completed")
    store.start_task(run, 1, type="dock")  # the controller dies here
    assert store.first_unfinished_task(run) == 1
    with pytest.raises(ResumeRefusedError, match=r"changed since run .* started"):
        store.resume_run(run, "cd" * 32)
    assert store.resume_run(run, SHA) == 1
    interrupted = store.tasks(run)[1]
    assert (interrupted.status, interrupted.error) == (
        "aborted",
        "interrupted: the run stopped during this task",
    )
    assert store.start_task(run, 1, type="dock") == 2  # a second attempt
    store.finish_task(run, 1, "completed")
    store.start_task(run, 2, type="unlock")
    store.finish_task(run, 2, "completed")
    assert store.first_unfinished_task(run) is None
    assert [t.attempt for t in store.tasks(run)] == [1, 2, 1]
    with pytest.raises(ResumeRefusedError, match="nothing to resume"):
        store.resume_run(run, SHA)
    store.finish_run(run, "completed")
    with pytest.raises(ResumeRefusedError, match="completed; there is nothing to resume"):
        store.resume_run(run, SHA)


def test_find_run_by_prefix_and_latest(store: Store) -> None:
    a = store.start_run(
        "a.xml", SHA, cell_id="lab", simulation=True, task_count=1, run_id="20261201-100000-a-0001"
    )
    b = store.start_run(
        "b.xml", SHA, cell_id="lab", simulation=True, task_count=1, run_id="20261201-100000-b-0002"
    )
    assert store.find_run("20261201-100000-a").run_id == a
    assert store.find_run("latest").run_id == b
    with pytest.raises(StoreError, match="matches 2 runs"):
        store.find_run("20261201")
    with pytest.raises(StoreError, match="no run 'zzz'"):
        store.find_run("zzz")
    with pytest.raises(StoreError, match="no run 'zzz'"):
        store.run("zzz")


def test_run_ids_sort_by_time_and_name_the_file() -> None:
    from datetime import UTC, datetime

    run_id = new_run_id("tasks/Full Cell.xml", datetime(2026, 12, 14, 15, 30, 12, tzinfo=UTC))
    assert run_id.startswith("20261214-153012-full-cell-")
    assert len(run_id.split("-")[-1]) == 4


def test_a_store_of_another_schema_or_not_a_store(tmp_path: Path) -> None:
    folder = tmp_path / "old"
    folder.mkdir()
    db = sqlite3.connect(folder / "cell.sqlite")
    db.execute("PRAGMA user_version = 99")
    db.close()
    with pytest.raises(StoreError, match="store schema 99, this cell reads schema 1"):
        Store.open(folder)
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "cell.sqlite").write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError, match="not a usable cell store"):
        Store.open(junk)
    with pytest.raises(StoreError, match="no store here"):
        Store.open(tmp_path / "none", create=False)


# -- kill -9 --------------------------------------------------------------------------
WRITER = textwrap.dedent(
    """
    import sys
    from cell.compensation import CompensationLoop, LoopConfig
    from cell.geometry import Pose
    from cell.store import Store

    store = Store.open(sys.argv[1])
    run = store.start_run("loop.xml", "ab" * 32, cell_id="lab", simulation=True,
                          task_count=1_000_000)
    print("run", run, flush=True)
    P = Pose.from_translation([1e-4, 0.0, 0.0])
    for task in range(1_000_000):
        loop = CompensationLoop(Pose.identity(), LoopConfig(position_tolerance_m=1e-6))
        store.start_task(run, task, type="adjust", task_id=f"t{task}", sourceline=task)
        print("start", task, flush=True)
        for k in range(3):
            store.record_iteration(run, task, loop.update(P, P, float(k)))
            print("iteration", task, k, flush=True)
        if task % 4 == 3:
            store.record_fault(run, "robot/r1", "following_error", "x", task_index=task)
            print("fault", task, flush=True)
        store.finish_task(run, task, "completed", result={"iterations": 3})
        print("end", task, flush=True)
    """
)


@pytest.mark.parametrize("events", [7, 40, 113])
def test_journal_is_consistent_after_kill_9(tmp_path: Path, events: int) -> None:
    """Every event whose call returned is there; nothing is half-written; SQLite is intact."""
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    writer = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "runs")],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert writer.stdout is not None
    printed: list[list[str]] = []
    while len(printed) < events + 1:
        line = writer.stdout.readline()
        assert line, "the writer stopped early"
        printed.append(line.split())
    time.sleep(0.003 * (events % 5))  # land the kill at different points of a transaction
    os.kill(writer.pid, signal.SIGKILL)
    rest = writer.stdout.read()  # through the same buffer readline() filled
    writer.stdout.close()
    assert writer.wait(timeout=30) == -signal.SIGKILL
    # only whole lines: a line the kill cut short reports nothing
    printed += [line.split() for line in rest.splitlines(keepends=True) if line.endswith("\n")]

    run_id = printed[0][1]
    with Store.open(tmp_path / "runs") as store:
        assert store.integrity_check() == "ok"
        tasks = {t.task_index: t for t in store.tasks(run_id)}
        steps = {(i.task_index, i.iteration) for i in store.iterations(run_id)}
        faults = {f.task_index for f in store.faults(run_id)}
        for event, *args in printed[1:]:
            task = int(args[0])
            if event == "start":
                assert task in tasks
            elif event == "iteration":
                assert (task, int(args[1])) in steps
            elif event == "fault":
                assert task in faults
            else:
                assert tasks[task].status == "completed"
                assert tasks[task].result == {"iterations": 3}
        # at most one event committed after the last one reported: the call the kill cut short
        committed = (
            len(tasks)
            + len(steps)
            + len(faults)
            + sum(t.status == "completed" for t in tasks.values())
        )
        assert len(printed) - 1 <= committed <= len(printed)
        running = [t for t in tasks.values() if t.status == "running"]
        assert len(running) <= 1
        assert all((t.status == "running") == (t.finished_at is None) for t in tasks.values())
        assert store.run(run_id).interrupted
        assert store.first_unfinished_task(run_id) == sum(
            t.status == "completed" for t in tasks.values()
        )
