"""Training samples from the run journal: a cell learns from its own history.

Every compensation step in the journal holds L (the tracker's pose of P) and R (the
robot's), so each is a sample of the error L − R at R's position. The payload is the one
the controller declared for that task, journalled in the task's result as
``declared_payload_kg`` (the tool data of the task file, possibly wrong: what a model can
know at run time too). Steps without L, R or a declared payload are skipped and counted.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from cell.learning.samples import Samples
from cell.store import Store

__all__ = ["PAYLOAD_KEY", "samples_from_journal"]

PAYLOAD_KEY = "declared_payload_kg"


def samples_from_journal(store: Store, run_ids: Iterable[str] | None = None) -> Samples:
    """Every journalled step with L, R and a declared payload, in the runs given (or all)."""
    runs = list(run_ids) if run_ids is not None else [r.run_id for r in store.runs()]
    positions, payloads, errors = [], [], []
    skipped = 0
    for run_id in runs:
        declared = {}
        for task in store.tasks(run_id):
            value = task.result.get(PAYLOAD_KEY) if isinstance(task.result, dict) else None
            if isinstance(value, int | float):
                declared[(task.task_index, task.attempt)] = float(value)
        for step in store.iterations(run_id):
            payload = declared.get((step.task_index, step.attempt))
            if step.L is None or step.R is None or payload is None:
                skipped += 1
                continue
            positions.append(step.R.position)
            payloads.append(payload)
            errors.append(step.L.position - step.R.position)
    source = f"journal {store.path}: {len(runs)} runs, {len(payloads)} steps"
    if skipped:
        source += f" ({skipped} without L, R or a declared payload skipped)"
    if not payloads:
        raise ValueError(f"{source}: nothing to learn from")
    return Samples(np.array(positions), np.array(payloads), np.array(errors), source)
