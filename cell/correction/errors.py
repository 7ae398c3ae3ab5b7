"""What the correction refuses: input it cannot correct from, with the reason."""

from __future__ import annotations

__all__ = ["CorrectionError"]


class CorrectionError(ValueError):
    """A recorded run or a parameter the correction cannot work with; the message says why."""
