# ruff: noqa: N818 - the names are the contract's
"""The typed errors of `cell.clients`, as CLIENTS-CONTRACT.md fixes them.

Installed as ``cell.clients`` by ``conftest.py`` only while the real package is not
part of the product yet, so that the controller's tests run against the contract.
"""

from __future__ import annotations


class DeviceError(RuntimeError):
    def __init__(self, device: str, code: str, reason: str) -> None:
        super().__init__(f"{device}: {reason}")
        self.device, self.code, self.reason = device, code, reason


class DeviceLost(DeviceError):
    pass


class DeviceStalled(DeviceError):
    pass


class DeviceRefused(DeviceError):
    pass


class DeviceDeadline(DeviceError):
    pass


class BeamBroken(DeviceError):
    pass


class EStopActive(DeviceError):
    pass


class CellClients:  # only a name for type hints; the double implements it
    pass
