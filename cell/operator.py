"""The operator: acknowledgements of instructions, on a terminal or automatically (``--yes``)."""

from __future__ import annotations

import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol, TextIO

POLL_S = 0.2
"""How often a waiting prompt looks whether the run was aborted, s."""


@dataclass(frozen=True)
class Acknowledgement:
    accepted: bool
    by: Literal["operator", "auto"]
    reason: str = ""


class Operator(Protocol):
    def acknowledge(self, text: str, timeout_s: float | None = None) -> Acknowledgement:
        """Show ``text`` and return when the operator has answered, or the timeout passed."""
        ...


class OperatorUnavailableError(RuntimeError):
    """An acknowledgement is needed but nobody can give it."""


class AutoOperator:
    """Acknowledges every instruction at once (``--yes``), after showing it."""

    def __init__(self, out: TextIO | None = None) -> None:
        self._out = out

    def acknowledge(self, text: str, timeout_s: float | None = None) -> Acknowledgement:
        out = self._out or sys.stdout
        print(f"operator: {text} [acknowledged automatically]", file=out, flush=True)
        return Acknowledgement(True, "auto")


class TerminalOperator:
    """Asks on a terminal: Enter acknowledges, ``a`` then Enter aborts.

    It refuses to wait on a stream that is not a terminal, because then no
    one is there to answer: a scripted run passes ``--yes``.
    """

    def __init__(self, stdin: TextIO | None = None, out: TextIO | None = None) -> None:
        self._in = stdin or sys.stdin
        self._out = out or sys.stdout
        self.interrupted: Callable[[], bool] = lambda: False
        """Polled while waiting: the run was aborted meanwhile (Ctrl-C), so stop asking."""

    def acknowledge(self, text: str, timeout_s: float | None = None) -> Acknowledgement:
        if not self._in.isatty():
            raise OperatorUnavailableError(
                "an operator acknowledgement is needed but stdin is not a terminal: "
                "run with --yes to acknowledge automatically"
            )
        print(f"\noperator: {text}", file=self._out)
        print("  [Enter] done, [a Enter] abort the run: ", end="", file=self._out, flush=True)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self._pollable():  # a stream in memory has no descriptor: read it at once
            if self.interrupted():
                print(file=self._out, flush=True)
                return Acknowledgement(False, "operator", "the run was aborted (Ctrl-C)")
            wait_s = POLL_S if deadline is None else min(POLL_S, deadline - time.monotonic())
            if wait_s <= 0:
                return Acknowledgement(False, "operator", f"no answer within {timeout_s:g} s")
            ready, _, _ = select.select([self._in], [], [], wait_s)
            if ready:
                break
        answer = self._in.readline().strip().lower()
        if answer in ("a", "abort"):
            return Acknowledgement(False, "operator", "the operator aborted")
        return Acknowledgement(True, "operator")

    def _pollable(self) -> bool:
        try:
            self._in.fileno()
        except OSError:  # io.UnsupportedOperation: a stream in memory
            return False
        return True
