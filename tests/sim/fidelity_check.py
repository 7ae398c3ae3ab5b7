"""Print fidelity rows (run pytest with -s to see them) and fail on any out of tolerance."""

from __future__ import annotations

from cell.bench.fidelity.table import FidelityRow


def check(rows: list[FidelityRow]) -> None:
    for row in rows:
        print(f"\n{row}")
    failed = [str(row) for row in rows if not row.passed]
    assert not failed, "\n".join(failed)
