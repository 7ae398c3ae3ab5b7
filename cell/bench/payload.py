"""``cell bench payload``: payload-aware compensation on seed 004's cell, judged by the truth.

For each seed, a new simulated KR6 cell (`devices.sim.payload_cell.PayloadCell`: seeded
true geometry, the ball-socket tool, the tracker's noise) and a fresh journal:

1. **Training.** DDPG (`cell.learning.ddpg`, the seed's state, action and reward) runs its
   episodes along the circumscribed polygon about a 50 mm circle (50 vertices, 0.1 mm
   out), the payload changed every 5 episodes through the seed's four (1.177-4.197 kg).
   Every visit is journalled as a compensation step (R, L, S) in a task that declares the
   payload. The baseline, ridge regression on position and payload (`cell.learning.ridge`),
   learns from that journal (`cell.learning.journal`): once from the first pass at each
   payload only (4 passes), once from all of it (the same experience as DDPG).
2. **Without the tracker.** Each method commands every vertex once per pass, corrected for
   the payload the task declares; the true tool point is compared with the vertex. Constant
   payload: one pass at each of the four. Changing payload: one pass with the payload
   changed every 8 steps (seed fig. 6), cycling through the four.
3. **Under the tracker loop.** At every fifth vertex an adjust (`cell.compensation`): the
   approach goes through the robot's model (as when the tracker does not see where the
   robot stands), with the method's correction as feed-forward, then S = B·L⁻¹·R until
   ε_p ≤ 50 µm; corrections are counted, and the true error left is measured.

The payload is declared correctly unless ``--declared-offset-kg`` says otherwise.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rich.console import Console
from rich.table import Table

from cell.compensation import CompensationLoop, LoopConfig, LoopStatus
from cell.geometry import Pose
from cell.learning.ddpg import DDPGConfig, train_ddpg
from cell.learning.journal import PAYLOAD_KEY, samples_from_journal
from cell.learning.model import CompensationModel
from cell.learning.path import circumscribed_polygon
from cell.learning.ridge import fit_ridge
from cell.learning.samples import OutOfTrainingRange, Region, error_statistics
from cell.store import Store
from devices.sim.payload import SEED_004_PAYLOADS_KG, SEED_004_TOOL_COG_M, Payload, PayloadSchedule
from devices.sim.payload_cell import TRACKER_SIGMA_M, PayloadCell

__all__ = ["CIRCLE_CENTER_M", "CIRCLE_RADIUS_M", "PathEnvironmentInCell", "main"]

CIRCLE_CENTER_M = (0.5, 0.0, 0.35)
"""In the KR6's base frame: in front of the robot, the tool pointing down."""
CIRCLE_RADIUS_M = 0.05
CHANGE_EVERY_STEPS = 8  # seed 004 fig. 6
CHANGE_EVERY_EPISODES = 5  # seed 004 fig. 5: "changed after 5/10 rounds"
ADJUST_EVERY = 5
A_P_M = 5e-5

Array = NDArray[np.float64]
Correction = Callable[[Array, float], Array]


def _payloads() -> list[Payload]:
    return [Payload(m, SEED_004_TOOL_COG_M, f"{m:.3f} kg") for m in SEED_004_PAYLOADS_KG]


def _pose(position: Array) -> Pose:
    return Pose.from_quat(position.tolist(), [1.0, 0.0, 0.0, 0.0])


class PathEnvironmentInCell:
    """`cell.learning.ddpg.PathEnvironment` on a `PayloadCell`, every visit journalled."""

    def __init__(
        self,
        cell: PayloadCell,
        vertices: Array,
        store: Store,
        declared_offset_kg: float = 0.0,
    ) -> None:
        self.cell, self.vertices, self.store = cell, vertices, store
        self.declared_offset_kg = declared_offset_kg
        self.payloads = _payloads()
        self.runs: list[str] = []
        self._schedule = PayloadSchedule.constant(self.payloads[0])
        self._run = ""

    def begin(self, episode: int) -> Array:
        payload = self.payloads[(episode // CHANGE_EVERY_EPISODES) % len(self.payloads)]
        return self.begin_schedule(PayloadSchedule.constant(payload), f"episode {episode}")

    def begin_schedule(self, schedule: PayloadSchedule, name: str) -> Array:
        if self._run:
            self.store.finish_run(self._run, "completed")
        self._schedule = schedule
        self._run = self.store.start_run(
            f"{name}.path",
            "0" * 64,
            cell_id=f"kr6-{self.cell.seed}",
            simulation=True,
            task_count=len(self.vertices),
            run_id=f"seed{self.cell.seed}-{name.replace(' ', '')}",
        )
        self.runs.append(self._run)
        declared = [
            schedule.at(i).mass_kg + self.declared_offset_kg for i in range(len(self.vertices))
        ]
        return np.c_[self.vertices, declared]

    def act(self, step: int, action_m: Array) -> Array:
        payload = self._schedule.at(step)
        if payload is not self.cell.payload:
            self.cell.set_payload(payload)
        vertex = self.vertices[step]
        visit = self.cell.visit(vertex + action_m)
        # Journalled as a compensation step at the vertex, L and R of the tool point.
        store, run = self.store, self._run
        store.start_task(run, step, type="adjust")
        loop = CompensationLoop(_pose(vertex), LoopConfig(position_tolerance_m=A_P_M))
        measured, reported = _pose(visit.measured), _pose(visit.reported)
        store.record_iteration(
            run, step, loop.update(measured, reported, 0.0), measured=measured, reported=reported
        )
        declared = payload.mass_kg + self.declared_offset_kg
        store.finish_task(run, step, "completed", result={PAYLOAD_KEY: declared})
        self.last_true = visit.true
        return visit.measured

    def close(self) -> None:
        if self._run:
            self.store.finish_run(self._run, "completed")
            self._run = ""


@dataclass
class Row:
    condition: str
    method: str
    errors_m: list[Array] = field(default_factory=list)
    corrections: list[int] = field(default_factory=list)
    loop_errors_m: list[Array] = field(default_factory=list)
    failed: int = 0
    refused: int = 0
    training_s: list[float] = field(default_factory=list)
    training_cpu_s: list[float] = field(default_factory=list)

    def delta(self, correction: Correction | None, vertex: Array, payload_kg: float) -> Array:
        """The method's correction; none where the model refuses (counted): the tracker alone."""
        if correction is None:
            return np.zeros(3)
        try:
            return correction(vertex, payload_kg)
        except OutOfTrainingRange:
            self.refused += 1
            return np.zeros(3)


@dataclass
class Models:
    corrections: dict[str, Correction | None]
    training_s: dict[str, float]
    training_cpu_s: dict[str, float]
    saved: list[CompensationModel]
    ddpg_curve: list[float]


def _train(
    cell: PayloadCell, vertices: Array, store: Store, episodes: int, seed: int, offset: float
) -> Models:
    env = PathEnvironmentInCell(cell, vertices, store, offset)
    low, high = SEED_004_PAYLOADS_KG[0] + offset, SEED_004_PAYLOADS_KG[-1] + offset
    started, cpu = time.perf_counter(), time.process_time()
    policy, history = train_ddpg(env, episodes, (low, high), seed=seed, config=DDPGConfig())
    env.close()
    ddpg_s, ddpg_cpu = time.perf_counter() - started, time.process_time() - cpu
    runs = env.runs
    all_samples = samples_from_journal(store, runs)
    region = Region.of(all_samples)
    description = {
        "robot": "simulated KR6 R900 sixx",
        "frame": "robot base",
        "path": f"polygon about a {CIRCLE_RADIUS_M * 1e3:g} mm circle at "
        f"{[round(c * 1e3) for c in CIRCLE_CENTER_M]} mm, {len(vertices)} vertices",
        "seed": cell.seed,
    }
    ddpg = CompensationModel(
        "ddpg",
        policy,
        region,
        {
            **description,
            "episodes": episodes,
            "steps": episodes * len(vertices),
            "seconds": ddpg_s,
            "env_seconds": history.env_seconds,
        },
        {"mean_m": history.mean_error_m[-1]},
        name=f"ddpg-seed{cell.seed}",
    )
    rng = np.random.default_rng(seed)
    models: dict[str, Correction | None] = {"none": None}
    times = {"none": 0.0, "DDPG": ddpg_s}
    cpu_times = {"none": 0.0, "DDPG": ddpg_cpu}
    saved = [ddpg]
    first_passes = [runs[i] for i in range(0, min(episodes, 4 * CHANGE_EVERY_EPISODES), 5)]
    for name, used in (("ridge, 4 passes", first_passes), ("ridge, all", runs)):
        started, cpu = time.perf_counter(), time.process_time()
        samples = samples_from_journal(store, used)
        training, validation = samples.split(0.2, rng)
        ridge, stats = fit_ridge(training, validation)
        times[name] = time.perf_counter() - started
        cpu_times[name] = time.process_time() - cpu
        model = CompensationModel(
            "ridge",
            ridge,
            Region.of(samples),
            {
                **description,
                "source": samples.source,
                "samples": len(samples),
                "seconds": times[name],
            },
            stats,
            name=f"ridge-seed{cell.seed}-{len(used)}runs",
        )
        saved.append(model)
        models[name] = _correction(model)
    models["DDPG"] = _correction(ddpg)
    return Models(models, times, cpu_times, saved, history.mean_error_m)


def _correction(model: CompensationModel) -> Correction:
    return lambda position, payload: model.correction(position, payload)[0]


def _evaluate(
    cell: PayloadCell,
    vertices: Array,
    schedule: PayloadSchedule,
    correction: Correction | None,
    offset: float,
    row: Row,
) -> None:
    """One pass without the tracker, then the adjusts under the loop (truth judges both)."""
    for step, vertex in enumerate(vertices):
        payload = schedule.at(step)
        cell.set_payload(payload)
        visit = cell.visit(vertex + row.delta(correction, vertex, payload.mass_kg + offset))
        row.errors_m.append(visit.true - vertex)
    config = LoopConfig(position_tolerance_m=A_P_M, max_iterations=10)
    for step in range(0, len(vertices), ADJUST_EVERY):
        vertex = vertices[step]
        payload = schedule.at(step)
        cell.set_payload(payload)
        cell.visit(vertices[(step + len(vertices) // 2) % len(vertices)])  # come from afar
        command = vertex + row.delta(correction, vertex, payload.mass_kg + offset)
        loop = CompensationLoop(_pose(vertex), config)
        while True:
            visit = cell.visit(command)
            iteration = loop.update(_pose(visit.measured), _pose(visit.reported), 0.0)
            if iteration.steer is None:
                break
            command = iteration.steer.position  # S = B·L⁻¹·R, the tool point's next command
        if loop.status is not LoopStatus.CONVERGED:
            row.failed += 1
        row.corrections.append(sum(1 for i in loop.iterations if i.steer is not None))
        row.loop_errors_m.append(visit.true - vertex)


def run_seed(
    seed: int, episodes: int, offset: float, rows: dict[tuple[str, str], Row], save: Path | None
) -> list[float]:
    cell = PayloadCell(seed=seed)
    vertices = circumscribed_polygon(CIRCLE_CENTER_M, CIRCLE_RADIUS_M)
    with tempfile.TemporaryDirectory(prefix="bench-payload-") as folder, Store.open(
        folder, synchronous="NORMAL"
    ) as store:  # fmt: skip
        models = _train(cell, vertices, store, episodes, seed, offset)
    if save is not None:
        for model in models.saved:
            model.save(save / f"{model.name}.json")
    payloads = _payloads()
    conditions = [(f"constant {p.name}", PayloadSchedule.constant(p)) for p in payloads]
    conditions.append(
        (
            "changing every 8 steps",
            PayloadSchedule.every(CHANGE_EVERY_STEPS, payloads, len(vertices)),
        )
    )
    for name, correction in models.corrections.items():
        for condition, schedule in conditions:
            group = "changing" if condition.startswith("changing") else "constant"
            row = rows.setdefault((group, name), Row(group, name))
            _evaluate(cell, vertices, schedule, correction, offset, row)
        for group in ("constant", "changing"):
            rows[(group, name)].training_s.append(models.training_s[name])
            rows[(group, name)].training_cpu_s.append(models.training_cpu_s[name])
    return models.ddpg_curve


def _um(values: list[Array]) -> list[str]:
    stats = error_statistics(np.array(values))
    return [f"{stats[k] * 1e3:.3f}" for k in ("mean_m", "p95_m", "max_m")]


def main(
    seeds: int = 3,
    episodes: int = 40,
    first_seed: int = 0,
    declared_offset_kg: float = 0.0,
    save: Path | None = None,
    console: Console | None = None,
) -> dict[tuple[str, str], Row]:
    console = console or Console(width=200)
    rows: dict[tuple[str, str], Row] = {}
    started = time.perf_counter()
    curves = []
    for seed in range(first_seed, first_seed + seeds):
        curves.append(run_seed(seed, episodes, declared_offset_kg, rows, save))
        console.print(f"seed {seed} done ({time.perf_counter() - started:.0f} s)")
    _print(console, rows, seeds, episodes, declared_offset_kg, curves)
    return rows


def _print(
    console: Console,
    rows: dict[tuple[str, str], Row],
    seeds: int,
    episodes: int,
    offset: float,
    curves: list[list[float]],
) -> None:
    declared = "as carried" if offset == 0.0 else f"{offset:+g} kg off"
    table = Table(
        title=f"Position error of the tool point by the simulation's truth (mm), {seeds} seeded "
        f"KR6 cells, DDPG {episodes} episodes, payload declared {declared}"
    )
    for column in (
        "payload",
        "method",
        "alone mean",
        "p95",
        "max",
        "FF+tracker corrections median",
        "mean",
        "max",
        "after loop mean",
        "p95",
        "not converged",
        "refused",
        "training s (cpu)",
    ):
        table.add_column(column, justify="left" if column in ("payload", "method") else "right")
    for row in rows.values():
        table.add_row(
            row.condition,
            row.method,
            *_um(row.errors_m),
            f"{statistics.median(row.corrections):g}",
            f"{statistics.fmean(row.corrections):.2f}",
            str(max(row.corrections)),
            *_um(row.loop_errors_m)[:2],
            str(row.failed),
            str(row.refused),
            f"{statistics.fmean(row.training_s):.1f} ({statistics.fmean(row.training_cpu_s):.1f})",
        )
    console.print(table)
    curve = np.mean(np.array(curves), axis=0) * 1e3
    marks = ", ".join(f"{i}: {curve[i]:.3f}" for i in range(0, len(curve), max(1, len(curve) // 8)))
    console.print(
        f"DDPG training: mean error per episode (mm, exploration included), by episode: {marks}, "
        f"last: {curve[-1]:.3f}. Tracker σ {TRACKER_SIGMA_M * 1e6:g} µm per coordinate; "
        f"adjusts to a_p = {A_P_M * 1e6:g} µm every {ADJUST_EVERY} vertices. "
        "Seed 004: 0.1 mm constant, 0.3-0.4 mm changing payload."
    )
