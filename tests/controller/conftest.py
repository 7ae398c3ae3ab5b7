"""Controller tests: the `cell.clients` contract stands in until the real clients exist."""

from __future__ import annotations

import importlib.util
import sys

if importlib.util.find_spec("cell.clients") is None:
    from tests.controller import clients_contract

    sys.modules["cell.clients"] = clients_contract
