"""The operator dashboard in Rerun: the live cell in 3D, convergence plots and the task timeline.

`cell dashboard` runs it as its own process on any host that reaches the bus;
`start_recorder` runs the same thing as the controller's recorder of a run.
See docs/dashboard.md.

The names below load their module on first use, so that the controller, which only starts
the recorder as a process, never loads Rerun itself.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cell.dashboard.app import Dashboard, DashboardStats, run_dashboard
    from cell.dashboard.blueprint import default_blueprint
    from cell.dashboard.layout import CellLayout
    from cell.dashboard.recorder import RecorderError, RecorderProcess, start_recorder
    from cell.dashboard.sinks import SinkError, Sinks, close_recording, open_recording

_MODULES = {
    "CellLayout": "layout",
    "Dashboard": "app",
    "DashboardStats": "app",
    "RecorderError": "recorder",
    "RecorderProcess": "recorder",
    "SinkError": "sinks",
    "Sinks": "sinks",
    "close_recording": "sinks",
    "default_blueprint": "blueprint",
    "open_recording": "sinks",
    "run_dashboard": "app",
    "start_recorder": "recorder",
}

__all__ = [
    "CellLayout",
    "Dashboard",
    "DashboardStats",
    "RecorderError",
    "RecorderProcess",
    "SinkError",
    "Sinks",
    "close_recording",
    "default_blueprint",
    "open_recording",
    "run_dashboard",
    "start_recorder",
]


def __getattr__(name: str) -> Any:
    module = _MODULES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
