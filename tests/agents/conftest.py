"""The simulated cell as processes, shared by the agents' tests that leave it as they found it.

Each such test starts from a ``reset`` to a seed; tests that kill or freeze agents for good
start a cell of their own. It runs with the description's seed: an agent restarted after a
kill (`SimCell.restart`) comes back with that seed, so a test that restarts one resets the
cell to it first.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from cell.launcher import SimCell


@pytest.fixture(scope="package")
def simcell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimCell]:
    with SimCell(runs_dir=tmp_path_factory.mktemp("simcell")) as cell:
        yield cell
