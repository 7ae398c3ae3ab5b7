"""Settings of the whole suite: property tests assert behaviour, never wall-clock time."""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("cell", deadline=None)
settings.load_profile("cell")
