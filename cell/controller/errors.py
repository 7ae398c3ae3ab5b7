"""Why the controller stopped a task: each error carries a reason an operator can act on."""

from __future__ import annotations


class ControllerError(RuntimeError):
    """A task cannot go on. ``code`` names the kind of stop for events and the journal."""

    code = "controller"

    def __init__(self, reason: str, code: str | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        if code is not None:
            self.code = code


class MissingRelationError(ControllerError):
    """A fixed relation the task needs is in neither the store, the task file nor the cell."""

    code = "missing_relation"


class MeasurementError(ControllerError):
    """The tracker gave no usable measurement: beam not re-acquired, too few samples."""

    code = "measurement"


class LoopError(ControllerError):
    """The compensation loop ended without converging (divergence, limit, timeout)."""

    code = "compensation"


class PlantError(ControllerError):
    """The plant did not do what was asked in time (a clamp, a brake, a sensor)."""

    code = "plant"


class AbortError(ControllerError):
    """The run is stopped from outside: the operator (Ctrl-C) or the e-stop."""

    code = "aborted"
