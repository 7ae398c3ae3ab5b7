"""The typed errors of the device clients: every one names the device and says why."""

# ruff: noqa: N818 - the names say what happened to the device (DeviceLost, BeamBroken)

from __future__ import annotations

__all__ = [
    "BeamBroken",
    "CellHeld",
    "ControllerFault",
    "DeviceDeadline",
    "DeviceError",
    "DeviceLost",
    "DeviceRefused",
    "DeviceStalled",
    "EStopActive",
    "ProvenanceError",
]


class DeviceError(RuntimeError):
    """A device fault or refusal; ``str(e)`` reads ``"robot/r1: <reason>"``.

    ``device`` is the device's ``kind/id``, ``code`` a `cell.protocol.ErrorCode` value or
    the fault's kind (``lost``, ``stalled``, ``deadline``), ``reason`` the words for the
    operator.
    """

    def __init__(self, device: str, code: str, reason: str) -> None:
        self.device, self.code, self.reason = str(device), str(code), reason
        super().__init__(f"{self.device}: {reason}")

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.device, self.code, self.reason))


class DeviceLost(DeviceError):
    """Its liveliness token vanished (killed, crashed, network, router down), or never came."""


class DeviceStalled(DeviceError):
    """Alive, but its state stream went stale beyond its limit (e.g. the process is stopped)."""


class DeviceRefused(DeviceError):
    """The agent answered ``reply_err``: ``code`` is its ErrorCode (interlock, unreachable, ...)."""


class DeviceDeadline(DeviceError):
    """No reply (or no awaited state) within the deadline."""


class BeamBroken(DeviceError):
    """The tracker has no ok sample: ``code`` is its status (beam_broken, out_of_angle, ...)."""


class EStopActive(DeviceError):
    """The cell's e-stop is active."""


class ProvenanceError(DeviceError):
    """What arrived cannot be the device's: another session holds its token or answered in
    its name, or a measurement disagrees with its own stream. ``code``: ``impostor``,
    ``second_reply`` or ``stream``."""


class CellHeld(DeviceError):
    """Another controller holds the cell's lease: the reason says who, and since when."""


class ControllerFault(DeviceError):
    """This controller itself failed: ``device`` is the controller, ``code`` ``frozen`` (it
    was stopped or starved, so every device looked stale) or ``monitor`` (its fault
    monitor failed)."""
