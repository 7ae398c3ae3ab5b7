"""A protocol driver's TOML configuration (``--driver-config``): one table, checked key by key.

Every error names the file, the table and the key, and says what it must be. Paths in the
file are relative to the file.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["DriverConfigError", "DriverTable", "raise_priority"]


class DriverConfigError(ValueError):
    """A driver configuration the driver cannot use; the message names the file and key."""


class DriverTable:
    """The ``[name]`` table of a driver's TOML file, with typed, checked reads."""

    def __init__(self, path: str | Path, name: str, known: Iterable[str]) -> None:
        file = Path(path)
        try:
            data = tomllib.loads(file.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DriverConfigError(f"{file}: no such driver configuration file") from None
        except tomllib.TOMLDecodeError as exc:
            raise DriverConfigError(f"{file}: not valid TOML: {exc}") from None
        table = data.get(name)
        if not isinstance(table, dict):
            raise DriverConfigError(f"{file}: needs a [{name}] table (docs/drivers.md)")
        known = set(known)
        unknown = sorted(set(table) - known)
        if unknown:
            raise DriverConfigError(
                f"{file}: [{name}] has unknown keys {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        self.file, self.name, self.table = file, name, table

    def where(self, key: str) -> str:
        return f"{self.file}: [{self.name}] {key}"

    def get(self, key: str, default: Any = None) -> Any:
        return self.table.get(key, default)

    def number(self, key: str, default: float, low: float = 0.0) -> float:
        """A number > ``low``."""
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DriverConfigError(f"{self.where(key)} must be a number, got {value!r}")
        if not math.isfinite(value) or value <= low:
            raise DriverConfigError(f"{self.where(key)} must be a number > {low:g}, got {value!r}")
        return float(value)

    def text(self, key: str, default: str, choices: Iterable[str] | None = None) -> str:
        value = self.table.get(key, default)
        if not isinstance(value, str):
            raise DriverConfigError(f"{self.where(key)} must be a string, got {value!r}")
        if choices is not None and value not in set(choices):
            raise DriverConfigError(
                f"{self.where(key)} must be one of {', '.join(choices)}, got {value!r}"
            )
        return value

    def path(self, key: str, required: bool = True) -> Path | None:
        value = self.table.get(key)
        if value is None:
            if required:
                raise DriverConfigError(f"{self.where(key)} is needed: a file's path")
            return None
        where = Path(str(value))
        return where if where.is_absolute() else (self.file.parent / where).resolve()


def raise_priority(priority: int) -> str | None:
    """Run the calling thread under SCHED_FIFO ``priority`` (Linux); why not, if it cannot.

    The driver's socket thread blocks in select() between cycles, so a real-time priority
    only makes it run first when a robot message arrives (the ROS-Industrial RSI driver's
    advice too). 0 leaves the thread as it is.
    """
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f"cannot run at real-time priority {priority}: {exc}"
    return None
