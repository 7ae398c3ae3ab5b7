"""Persistence: calibrations and probed locations for later runs, and the journal of every run.

One SQLite database, ``<runs-dir>/cell.sqlite`` (default ``./runs``), and a
folder per run, ``<runs-dir>/<run-id>/``, for its report. The database is in WAL
mode, so ``cell runs`` can read while a run writes. Every event of the journal
(run and task start and end, each compensation iteration, device faults,
operator acknowledgements) is one transaction, committed before the call
returns. ``synchronous=FULL`` makes each commit wait for the WAL to reach the
disk: after a ``kill -9`` *or a power cut* the journal holds every event whose
call returned. NORMAL would survive the process being killed but could lose
the last commits on power loss, and the journal is the record of what the
robot did; events come at most a few per second, so the fsync is affordable
(``cell bench store`` measures both).

A task row is inserted when the task starts and completed in one update when it
ends; a CHECK constraint keeps ``running`` and ``finished_at IS NULL``
equivalent, so no task is ever half-written.

Disks fill up. The store keeps a reserve, ``<runs-dir>/.reserve`` (`RESERVE_BYTES`), that
it gives back the moment a write finds the disk full, and then writes again: a run whose
disk fills up can still journal its end and write its report. When even that fails the
write raises `StoreFullError`, which says so; nothing committed before is lost.

Files are for the cell's operators only: the runs folder and each run's folder are made
0750, the database (and its WAL) 0640.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import os
import re
import secrets
import shutil
import socket
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from cell.compensation import Iteration
from cell.geometry import Pose
from cell.pose_model import PoseModel

log = logging.getLogger(__name__)

DEFAULT_RUNS_DIR = Path("runs")
DATABASE_NAME = "cell.sqlite"
SCHEMA_VERSION = 1
RESERVE_NAME = ".reserve"
RESERVE_BYTES = 4 << 20
"""Space the store holds back for the end of a run (journal and report) on a full disk."""
DIRECTORY_MODE = 0o750
FILE_MODE = 0o640

_ADDED_COLUMNS = {"iterations": (("u_p_m", "REAL"), ("u_r_rad", "REAL"))}
"""U(P) of each iteration's measurement (`cell.uncertainty`), added to schema 1."""

RunState = Literal["running", "completed", "failed", "aborted"]
SavedKind = Literal["calibration", "location"]

_SCHEMA = """
CREATE TABLE runs (
    run_id TEXT PRIMARY KEY,
    task_file TEXT NOT NULL,
    task_sha256 TEXT NOT NULL,
    cell_id TEXT NOT NULL,
    simulation INTEGER NOT NULL,
    task_count INTEGER NOT NULL CHECK (task_count >= 0),
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    started_at REAL NOT NULL,
    finished_at REAL,
    status TEXT NOT NULL CHECK (status IN ('running', 'completed', 'failed', 'aborted')),
    error TEXT,
    CHECK ((status = 'running') = (finished_at IS NULL))
);
CREATE TABLE tasks (
    run_id TEXT NOT NULL REFERENCES runs (run_id),
    task_index INTEGER NOT NULL CHECK (task_index >= 0),
    attempt INTEGER NOT NULL CHECK (attempt >= 1),
    task_id TEXT,
    type TEXT NOT NULL,
    sourceline INTEGER NOT NULL,
    started_at REAL NOT NULL,
    finished_at REAL,
    status TEXT NOT NULL CHECK (status IN ('running', 'completed', 'failed', 'aborted')),
    error TEXT,
    result TEXT,
    PRIMARY KEY (run_id, task_index, attempt),
    CHECK ((status = 'running') = (finished_at IS NULL))
);
CREATE TABLE iterations (
    run_id TEXT NOT NULL,
    task_index INTEGER NOT NULL,
    attempt INTEGER NOT NULL,
    iteration INTEGER NOT NULL CHECK (iteration >= 0),
    t REAL NOT NULL,
    v TEXT NOT NULL,
    s TEXT,
    l TEXT,
    r TEXT,
    eps_p_m REAL NOT NULL,
    eps_r_rad REAL NOT NULL,
    saturated_position INTEGER NOT NULL,
    saturated_rotation INTEGER NOT NULL,
    status TEXT NOT NULL,
    u_p_m REAL,
    u_r_rad REAL,
    PRIMARY KEY (run_id, task_index, attempt, iteration),
    FOREIGN KEY (run_id, task_index, attempt) REFERENCES tasks (run_id, task_index, attempt)
);
CREATE TABLE faults (
    id INTEGER PRIMARY KEY,
    run_id TEXT NOT NULL REFERENCES runs (run_id),
    task_index INTEGER,
    t REAL NOT NULL,
    device TEXT NOT NULL,
    code TEXT NOT NULL,
    reason TEXT NOT NULL
);
CREATE TABLE acknowledgements (
    id INTEGER PRIMARY KEY,
    run_id TEXT NOT NULL REFERENCES runs (run_id),
    task_index INTEGER NOT NULL,
    t REAL NOT NULL,
    text TEXT NOT NULL,
    by TEXT NOT NULL CHECK (by IN ('operator', 'auto')),
    accepted INTEGER NOT NULL
);
CREATE TABLE saved (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL CHECK (kind IN ('calibration', 'location')),
    name TEXT NOT NULL,
    created_at REAL NOT NULL,
    run_id TEXT REFERENCES runs (run_id),
    task_index INTEGER,
    pose TEXT NOT NULL,
    residual_position_m REAL,
    residual_rotation_rad REAL,
    detail TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX saved_latest ON saved (kind, name, id);
"""


class StoreError(RuntimeError):
    """The store cannot do what was asked; the message says why and what to do."""


class ResumeRefusedError(StoreError):
    """``--resume`` of a run that cannot be resumed: finished, unknown, or its file changed."""


class StoreFullError(StoreError):
    """The disk holding the store is full, its reserve spent: the write did not happen."""


def make_directory(path: Path) -> None:
    """``path`` and its missing parents, the ones made here 0750 (whatever the umask)."""
    missing = [p for p in (path, *path.parents) if not p.exists()]
    path.mkdir(parents=True, exist_ok=True)
    for made in missing:
        with contextlib.suppress(OSError):
            os.chmod(made, DIRECTORY_MODE)


def _disk_full(exc: BaseException) -> bool:
    if isinstance(exc, sqlite3.Error):
        code = getattr(exc, "sqlite_errorcode", None)
        return code == sqlite3.SQLITE_FULL or "full" in str(exc)
    return isinstance(exc, OSError) and exc.errno == 28  # ENOSPC


def _journal_write(method: Callable[..., Any]) -> Callable[..., Any]:
    """A write that, on a full disk, spends the store's reserve and tries once more."""

    @functools.wraps(method)
    def write(self: Store, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except (sqlite3.Error, OSError) as exc:
            if not _disk_full(exc):
                raise StoreError(f"{self.path}: {exc}") from exc
            if self.release_reserve():
                log.warning("%s: the disk is full; the reserve is spent to go on", self.path)
                if self.on_full is not None:
                    self.on_full()
                try:
                    return method(self, *args, **kwargs)
                except (sqlite3.Error, OSError) as again:
                    if not _disk_full(again):
                        raise StoreError(f"{self.path}: {again}") from again
                    exc = again
            raise StoreFullError(self.full_message()) from exc

    return write


def _ts(value: float) -> datetime:
    return datetime.fromtimestamp(value, UTC)


def _ts_or_none(value: float | None) -> datetime | None:
    return None if value is None else _ts(value)


def _pose_json(pose: Pose) -> str:
    return PoseModel.from_pose(pose).model_dump_json()


def _pose(text: str) -> Pose:
    return PoseModel.model_validate_json(text).to_pose()


@dataclass(frozen=True)
class RunRecord:
    run_id: str
    task_file: str
    task_sha256: str
    cell_id: str
    simulation: bool
    task_count: int
    host: str
    pid: int
    started_at: datetime
    finished_at: datetime | None
    status: RunState
    error: str | None

    @property
    def interrupted(self) -> bool:
        """Marked running, but its controller process on this host is gone (e.g. killed)."""
        if self.status != "running" or self.host != socket.gethostname():
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False


@dataclass(frozen=True)
class TaskRecord:
    run_id: str
    task_index: int
    attempt: int
    task_id: str | None
    type: str
    sourceline: int
    started_at: datetime
    finished_at: datetime | None
    status: RunState
    error: str | None
    result: dict[str, Any]


@dataclass(frozen=True)
class IterationRecord:
    """One compensation step as journalled: V = B·L⁻¹, S (None once the loop ended), ε."""

    task_index: int
    attempt: int
    iteration: int
    t: datetime
    V: Pose
    S: Pose | None
    L: Pose | None
    R: Pose | None
    eps_p_m: float
    eps_r_rad: float
    saturated_position: bool
    saturated_rotation: bool
    status: str
    u_p_m: float | None = None
    """U(P) of L (k = 2), position and rotation; None where it was not known."""
    u_r_rad: float | None = None


@dataclass(frozen=True)
class FaultRecord:
    task_index: int | None
    t: datetime
    device: str
    code: str
    reason: str


@dataclass(frozen=True)
class AcknowledgementRecord:
    task_index: int
    t: datetime
    text: str
    by: Literal["operator", "auto"]
    accepted: bool


@dataclass(frozen=True)
class SavedPose:
    """A calibration (e.g. T_world_base) or a probed location, as saved."""

    id: int
    kind: SavedKind
    name: str
    created_at: datetime
    run_id: str | None
    task_index: int | None
    pose: Pose
    residual_position_m: float | None
    residual_rotation_rad: float | None
    detail: dict[str, Any]


def new_run_id(task_file: str | Path, now: datetime | None = None) -> str:
    """``20261214-153012-hexapod-3f2a``: UTC start time, task file name, 16 random bits."""
    moment = (now or datetime.now(UTC)).astimezone(UTC)
    stem = re.sub(r"[^a-z0-9]+", "-", Path(task_file).stem.lower()).strip("-")[:32] or "run"
    return f"{moment:%Y%m%d-%H%M%S}-{stem}-{secrets.token_hex(2)}"


class Store:
    """The cell's database. Open with `Store.open`; use as a context manager.

    One connection, shared by the threads of one process under a lock; other
    processes may read concurrently (WAL).
    """

    def __init__(self, connection: sqlite3.Connection, runs_dir: Path) -> None:
        self._db = connection
        self._lock = threading.RLock()
        self.runs_dir = runs_dir
        self.on_full: Callable[[], None] | None = None
        """Called once the reserve had to be spent: the disk is full, a run must end now,
        while what is left of the reserve still holds its end."""

    @classmethod
    def open(
        cls,
        runs_dir: str | Path = DEFAULT_RUNS_DIR,
        *,
        create: bool = True,
        synchronous: Literal["FULL", "NORMAL"] = "FULL",
    ) -> Store:
        """Open (and with ``create``, make) the store of a runs folder.

        ``synchronous="NORMAL"`` exists to measure what FULL costs; the journal
        uses FULL (see the module docstring).
        """
        folder = Path(runs_dir)
        path = folder / DATABASE_NAME
        if not create and not path.exists():
            raise StoreError(f"{path}: no store here; pass --runs-dir with the runs folder")
        try:
            make_directory(folder)
            if not path.exists():  # made by us with its mode, so that SQLite's WAL inherits it
                os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, FILE_MODE))
                os.chmod(path, FILE_MODE)
            connection = sqlite3.connect(
                path, timeout=10.0, isolation_level=None, check_same_thread=False
            )
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"{path}: cannot open the store: {exc}") from exc
        store = cls(connection, folder)
        store._prepare(path, synchronous)
        store.make_reserve()
        return store

    # -- the reserve for a full disk ---------------------------------------------------------
    @property
    def reserve_path(self) -> Path:
        return self.runs_dir / RESERVE_NAME

    def make_reserve(self) -> bool:
        """Hold `RESERVE_BYTES` back (allocated, not sparse); False if the disk cannot."""
        path = self.reserve_path
        with contextlib.suppress(OSError):
            if path.stat().st_size >= RESERVE_BYTES:
                return True
        try:
            fd = os.open(path, os.O_CREAT | os.O_WRONLY, FILE_MODE)
            try:
                os.posix_fallocate(fd, 0, RESERVE_BYTES)
            finally:
                os.close(fd)
        except OSError:
            path.unlink(missing_ok=True)
            return False
        return True

    def release_reserve(self) -> bool:
        """Give the reserve back to the disk; False if there was none left."""
        try:
            self.reserve_path.unlink()
        except FileNotFoundError:
            return False
        return True

    def full_message(self) -> str:
        free = shutil.disk_usage(self.runs_dir).free
        return (
            f"{self.path}: the disk is full ({free / 1e6:.1f} MB free, the store's reserve "
            "spent): the journal could not be written; what it held before is kept; free "
            "some space, or use another --runs-dir"
        )

    def _prepare(self, path: Path, synchronous: str) -> None:
        db = self._db
        try:
            db.execute("PRAGMA journal_mode = WAL")
            db.execute(f"PRAGMA synchronous = {'NORMAL' if synchronous == 'NORMAL' else 'FULL'}")
            db.execute("PRAGMA foreign_keys = ON")
            version = db.execute("PRAGMA user_version").fetchone()[0]
            if version == 0:
                with self._transaction():  # executescript would commit half-way
                    if db.execute("PRAGMA user_version").fetchone()[0] == 0:
                        for statement in _SCHEMA.split(";"):
                            if statement.strip():
                                db.execute(statement)
                        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            elif version != SCHEMA_VERSION:
                raise StoreError(
                    f"{path}: store schema {version}, this cell reads schema {SCHEMA_VERSION}: "
                    "use the cell version that wrote it, or a new --runs-dir"
                )
            self._add_columns()
        except sqlite3.DatabaseError as exc:
            db.close()
            raise StoreError(f"{path}: not a usable cell store: {exc}") from exc

    def _add_columns(self) -> None:
        """Columns added to schema 1 since it was first written (nullable, so old rows read)."""
        db = self._db
        for table, columns in _ADDED_COLUMNS.items():
            have = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
            for name, kind in columns:
                if name not in have:
                    with self._transaction():
                        db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")

    @property
    def path(self) -> Path:
        return self.runs_dir / DATABASE_NAME

    def close(self) -> None:
        with self._lock, contextlib.suppress(sqlite3.Error):
            self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One event: BEGIN IMMEDIATE … COMMIT, rolled back whole on any error."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
                self._db.execute("COMMIT")
            except BaseException:
                with contextlib.suppress(sqlite3.Error):
                    self._db.execute("ROLLBACK")
                raise

    def _query(self, sql: str, args: tuple[Any, ...] = ()) -> list[dict[str, Any]]:
        with self._lock:
            cursor = self._db.execute(sql, args)
            names = [d[0] for d in cursor.description]
            return [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]

    def run_dir(self, run_id: str) -> Path:
        return self.runs_dir / run_id

    def integrity_check(self) -> str:
        """``ok``, or SQLite's description of the damage."""
        rows = self._query("PRAGMA integrity_check")
        return "; ".join(str(next(iter(r.values()))) for r in rows)

    # -- runs --------------------------------------------------------------------------
    @_journal_write
    def start_run(
        self,
        task_file: str | Path,
        task_sha256: str,
        *,
        cell_id: str,
        simulation: bool,
        task_count: int,
        run_id: str | None = None,
    ) -> str:
        """Journal the start of a run and make its folder; returns the run id."""
        run_id = run_id or new_run_id(task_file)
        with self._transaction() as db:
            db.execute(
                "INSERT INTO runs (run_id, task_file, task_sha256, cell_id, simulation, "
                "task_count, host, pid, started_at, status) VALUES (?,?,?,?,?,?,?,?,?,?)",
                (
                    run_id,
                    str(task_file),
                    task_sha256,
                    cell_id,
                    int(simulation),
                    task_count,
                    socket.gethostname(),
                    os.getpid(),
                    time.time(),
                    "running",
                ),
            )
        make_directory(self.run_dir(run_id))
        return run_id

    @_journal_write
    def finish_run(self, run_id: str, status: RunState, error: str | None = None) -> None:
        if status == "running":
            raise ValueError("finish_run needs a final status: completed, failed or aborted")
        with self._transaction() as db:
            changed = db.execute(
                "UPDATE runs SET status = ?, finished_at = ?, error = ? "
                "WHERE run_id = ? AND status = 'running'",
                (status, time.time(), error, run_id),
            ).rowcount
            if changed != 1:
                raise StoreError(f"run {run_id} is not running, so it cannot finish")

    def run(self, run_id: str) -> RunRecord:
        rows = self._query("SELECT * FROM runs WHERE run_id = ?", (run_id,))
        if not rows:
            raise StoreError(f"{self.path}: no run {run_id!r}; `cell runs` lists them")
        return _run(rows[0])

    def runs(self, limit: int | None = None) -> list[RunRecord]:
        """Runs, newest first."""
        sql = "SELECT * FROM runs ORDER BY started_at DESC, run_id DESC"
        rows = self._query(sql + " LIMIT ?", (limit,)) if limit else self._query(sql)
        return [_run(r) for r in rows]

    def find_run(self, reference: str) -> RunRecord:
        """A run by id, unique id prefix, or ``latest``."""
        if reference == "latest":
            runs = self.runs(limit=1)
            if not runs:
                raise StoreError(f"{self.path}: no runs yet")
            return runs[0]
        pattern = reference.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        rows = self._query(
            "SELECT * FROM runs WHERE run_id LIKE ? ESCAPE '\\' ORDER BY run_id", (pattern + "%",)
        )
        exact = [r for r in rows if r["run_id"] == reference]
        if exact or len(rows) == 1:
            return _run((exact or rows)[0])
        if not rows:
            raise StoreError(f"{self.path}: no run {reference!r}; `cell runs` lists them")
        matches = ", ".join(r["run_id"] for r in rows[:5])
        raise StoreError(f"{reference!r} matches {len(rows)} runs ({matches}): give more of the id")

    # -- tasks ---------------------------------------------------------------------------
    @_journal_write
    def start_task(
        self,
        run_id: str,
        task_index: int,
        *,
        type: str,
        task_id: str | None = None,
        sourceline: int = 0,
    ) -> int:
        """Journal the start of a task; returns its attempt number (1, or more on resume)."""
        with self._transaction() as db:
            attempt = db.execute(
                "SELECT COALESCE(MAX(attempt), 0) + 1 FROM tasks "
                "WHERE run_id = ? AND task_index = ?",
                (run_id, task_index),
            ).fetchone()[0]
            db.execute(
                "INSERT INTO tasks (run_id, task_index, attempt, task_id, type, sourceline, "
                "started_at, status) VALUES (?,?,?,?,?,?,?,?)",
                (run_id, task_index, attempt, task_id, type, sourceline, time.time(), "running"),
            )
        return int(attempt)

    @_journal_write
    def finish_task(
        self,
        run_id: str,
        task_index: int,
        status: RunState,
        *,
        error: str | None = None,
        result: dict[str, Any] | None = None,
    ) -> None:
        """Journal the end of the task's running attempt, with what it measured."""
        if status == "running":
            raise ValueError("finish_task needs a final status: completed, failed or aborted")
        with self._transaction() as db:
            changed = db.execute(
                "UPDATE tasks SET status = ?, finished_at = ?, error = ?, result = ? "
                "WHERE run_id = ? AND task_index = ? AND status = 'running'",
                (status, time.time(), error, json.dumps(result or {}), run_id, task_index),
            ).rowcount
            if changed != 1:
                raise StoreError(f"run {run_id} task {task_index} is not running")

    def tasks(self, run_id: str) -> list[TaskRecord]:
        """The latest attempt of each task of a run that started, in sequence order."""
        rows = self._query(
            "SELECT * FROM tasks t WHERE run_id = ? AND attempt = (SELECT MAX(attempt) FROM "
            "tasks u WHERE u.run_id = t.run_id AND u.task_index = t.task_index) "
            "ORDER BY task_index",
            (run_id,),
        )
        return [_task(r) for r in rows]

    def first_unfinished_task(self, run_id: str) -> int | None:
        """The index of the first task without a completed attempt; None if all completed."""
        run = self.run(run_id)
        done = {
            r["task_index"]
            for r in self._query(
                "SELECT DISTINCT task_index FROM tasks WHERE run_id = ? AND status = 'completed'",
                (run_id,),
            )
        }
        return next((i for i in range(run.task_count) if i not in done), None)

    @_journal_write
    def resume_run(self, run_id: str, task_sha256: str) -> int:
        """Reopen a run for ``--resume``; returns the index of the first task to run.

        Refuses a completed run and a task file whose content changed. A task
        left running by a crash is journalled as aborted before the run goes on.
        """
        run = self.run(run_id)
        if run.status == "completed":
            raise ResumeRefusedError(f"run {run_id} completed; there is nothing to resume")
        if run.task_sha256 != task_sha256:
            raise ResumeRefusedError(
                f"{run.task_file} changed since run {run_id} started (sha256 "
                f"{run.task_sha256[:12]}…, now {task_sha256[:12]}…): start a new run instead"
            )
        first = self.first_unfinished_task(run_id)
        if first is None:
            raise ResumeRefusedError(
                f"every task of run {run_id} completed; there is nothing to resume"
            )
        with self._transaction() as db:
            db.execute(
                "UPDATE tasks SET status = 'aborted', finished_at = ?, "
                "error = 'interrupted: the run stopped during this task' "
                "WHERE run_id = ? AND status = 'running'",
                (time.time(), run_id),
            )
            db.execute(
                "UPDATE runs SET status = 'running', finished_at = NULL, error = NULL, "
                "host = ?, pid = ? WHERE run_id = ?",
                (socket.gethostname(), os.getpid(), run_id),
            )
        return first

    # -- events ------------------------------------------------------------------------
    @_journal_write
    def record_iteration(
        self,
        run_id: str,
        task_index: int,
        iteration: Iteration,
        *,
        measured: Pose | None = None,
        reported: Pose | None = None,
    ) -> None:
        """Journal one step of `cell.compensation.CompensationLoop` for the task's running
        attempt: V, S, ε_p, ε_r, saturation and the loop status (thesis 4.11-4.16), with the
        L and R it was computed from and U(P) of L."""
        with self._transaction() as db:
            row = db.execute(
                "SELECT attempt FROM tasks WHERE run_id = ? AND task_index = ? "
                "AND status = 'running'",
                (run_id, task_index),
            ).fetchone()
            if row is None:
                raise StoreError(f"run {run_id} task {task_index} is not running")
            u = iteration.uncertainty
            db.execute(
                "INSERT INTO iterations (run_id, task_index, attempt, iteration, t, v, s, l, r, "
                "eps_p_m, eps_r_rad, saturated_position, saturated_rotation, status, u_p_m, "
                "u_r_rad) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    run_id,
                    task_index,
                    row[0],
                    iteration.index,
                    time.time(),
                    _pose_json(iteration.error),
                    None if iteration.steer is None else _pose_json(iteration.steer),
                    None if measured is None else _pose_json(measured),
                    None if reported is None else _pose_json(reported),
                    float(iteration.position_error_m),
                    float(iteration.rotation_error_rad),
                    int(iteration.position_saturated),
                    int(iteration.rotation_saturated),
                    iteration.status.value,
                    None if u is None else u.position_m,
                    None if u is None else u.rotation_rad,
                ),
            )

    def iterations(self, run_id: str, task_index: int | None = None) -> list[IterationRecord]:
        sql = "SELECT * FROM iterations WHERE run_id = ?"
        args: tuple[Any, ...] = (run_id,)
        if task_index is not None:
            sql, args = sql + " AND task_index = ?", (run_id, task_index)
        rows = self._query(sql + " ORDER BY task_index, attempt, iteration", args)
        return [_iteration(r) for r in rows]

    @_journal_write
    def record_fault(
        self, run_id: str, device: str, code: str, reason: str, task_index: int | None = None
    ) -> None:
        with self._transaction() as db:
            db.execute(
                "INSERT INTO faults (run_id, task_index, t, device, code, reason) "
                "VALUES (?,?,?,?,?,?)",
                (run_id, task_index, time.time(), device, code, reason),
            )

    def faults(self, run_id: str) -> list[FaultRecord]:
        rows = self._query("SELECT * FROM faults WHERE run_id = ? ORDER BY id", (run_id,))
        return [
            FaultRecord(r["task_index"], _ts(r["t"]), r["device"], r["code"], r["reason"])
            for r in rows
        ]

    @_journal_write
    def record_acknowledgement(
        self,
        run_id: str,
        task_index: int,
        text: str,
        *,
        by: Literal["operator", "auto"],
        accepted: bool,
    ) -> None:
        with self._transaction() as db:
            db.execute(
                "INSERT INTO acknowledgements (run_id, task_index, t, text, by, accepted) "
                "VALUES (?,?,?,?,?,?)",
                (run_id, task_index, time.time(), text, by, int(accepted)),
            )

    def acknowledgements(self, run_id: str) -> list[AcknowledgementRecord]:
        rows = self._query("SELECT * FROM acknowledgements WHERE run_id = ? ORDER BY id", (run_id,))
        return [
            AcknowledgementRecord(
                r["task_index"], _ts(r["t"]), r["text"], r["by"], bool(r["accepted"])
            )
            for r in rows
        ]

    # -- calibrations and locations ------------------------------------------------------
    def save_calibration(
        self,
        name: str,
        pose: Pose,
        *,
        residual_position_m: float | None = None,
        residual_rotation_rad: float | None = None,
        run_id: str | None = None,
        task_index: int | None = None,
        detail: dict[str, Any] | None = None,
    ) -> SavedPose:
        """Save a calibrated relation, e.g. ``T_world_base`` or ``T_flange_c2`` (thesis ch. 6)."""
        return self._save(
            "calibration",
            name,
            pose,
            residual_position_m,
            residual_rotation_rad,
            run_id,
            task_index,
            detail,
        )

    def save_location(
        self,
        name: str,
        pose: Pose,
        *,
        residual_position_m: float | None = None,
        residual_rotation_rad: float | None = None,
        run_id: str | None = None,
        task_index: int | None = None,
        detail: dict[str, Any] | None = None,
    ) -> SavedPose:
        """Save a probed location (T_world_capto of a module or frame) under a name."""
        return self._save(
            "location",
            name,
            pose,
            residual_position_m,
            residual_rotation_rad,
            run_id,
            task_index,
            detail,
        )

    @_journal_write
    def _save(
        self,
        kind: SavedKind,
        name: str,
        pose: Pose,
        residual_position_m: float | None,
        residual_rotation_rad: float | None,
        run_id: str | None,
        task_index: int | None,
        detail: dict[str, Any] | None,
    ) -> SavedPose:
        if not name:
            raise ValueError(f"a saved {kind} needs a name")
        with self._transaction() as db:
            cursor = db.execute(
                "INSERT INTO saved (kind, name, created_at, run_id, task_index, pose, "
                "residual_position_m, residual_rotation_rad, detail) VALUES (?,?,?,?,?,?,?,?,?)",
                (
                    kind,
                    name,
                    time.time(),
                    run_id,
                    task_index,
                    _pose_json(pose),
                    residual_position_m,
                    residual_rotation_rad,
                    json.dumps(detail or {}),
                ),
            )
            saved_id = cursor.lastrowid
        rows = self._query("SELECT * FROM saved WHERE id = ?", (saved_id,))
        return _saved(rows[0])

    def latest_calibration(self, name: str) -> SavedPose | None:
        return self._latest("calibration", name)

    def latest_location(self, name: str) -> SavedPose | None:
        return self._latest("location", name)

    def _latest(self, kind: SavedKind, name: str) -> SavedPose | None:
        rows = self._query(
            "SELECT * FROM saved WHERE kind = ? AND name = ? ORDER BY id DESC LIMIT 1",
            (kind, name),
        )
        return _saved(rows[0]) if rows else None

    def latest_all(self, kind: SavedKind) -> dict[str, SavedPose]:
        """The latest of every name of a kind."""
        rows = self._query(
            "SELECT * FROM saved WHERE id IN (SELECT MAX(id) FROM saved WHERE kind = ? "
            "GROUP BY name) ORDER BY name",
            (kind,),
        )
        return {r["name"]: _saved(r) for r in rows}


def _run(r: dict[str, Any]) -> RunRecord:
    return RunRecord(
        **r
        | {
            "simulation": bool(r["simulation"]),
            "started_at": _ts(r["started_at"]),
            "finished_at": _ts_or_none(r["finished_at"]),
        }
    )


def _task(r: dict[str, Any]) -> TaskRecord:
    return TaskRecord(
        **r
        | {
            "started_at": _ts(r["started_at"]),
            "finished_at": _ts_or_none(r["finished_at"]),
            "result": json.loads(r["result"]) if r["result"] else {},
        }
    )


def _iteration(r: dict[str, Any]) -> IterationRecord:
    return IterationRecord(
        task_index=r["task_index"],
        attempt=r["attempt"],
        iteration=r["iteration"],
        t=_ts(r["t"]),
        V=_pose(r["v"]),
        S=_pose(r["s"]) if r["s"] else None,
        L=_pose(r["l"]) if r["l"] else None,
        R=_pose(r["r"]) if r["r"] else None,
        eps_p_m=r["eps_p_m"],
        eps_r_rad=r["eps_r_rad"],
        saturated_position=bool(r["saturated_position"]),
        saturated_rotation=bool(r["saturated_rotation"]),
        status=r["status"],
        u_p_m=r.get("u_p_m"),
        u_r_rad=r.get("u_r_rad"),
    )


def _saved(r: dict[str, Any]) -> SavedPose:
    return SavedPose(
        **r
        | {
            "created_at": _ts(r["created_at"]),
            "pose": _pose(r["pose"]),
            "detail": json.loads(r["detail"]),
        }
    )
