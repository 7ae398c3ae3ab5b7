"""``cell`` whose device layer is the in-process simulated cell of ``simcell.py``.

Run as ``python tests/controller/sim_cli.py execute ...`` with the repository on
PYTHONPATH: the real command line, the real controller, the simulated cell in-process
instead of agents on a bus.
"""

from __future__ import annotations

from cell.controller import session
from tests.controller.simcell import connect_double

session.connect_cell = connect_double  # type: ignore[assignment]

from cell.cli import main  # noqa: E402

main()
