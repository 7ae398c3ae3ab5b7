"""The end of a run with a module in the chuck: lock it where it stands, and say what is left.

A run that fails during a reconfiguration (between ``unlock`` and ``lock``) would leave
the module docked and free to move. Before the run ends the controller locks it through
the PLC where it stands, if it can, and the summary and the report name every module the
run left docked, its brake's state and what the operator must do (`cell.report.ModuleLeft`).
The e-stop drops the PLC's outputs, which engages the brakes by itself.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cell.clients.errors import DeviceError, EStopActive
from cell.report import ModuleLeft

if TYPE_CHECKING:
    from cell.controller.context import ControllerContext

__all__ = ["modules_left", "restore_unlocked_modules", "secure_unlocked_modules"]


def secure_unlocked_modules(context: ControllerContext) -> dict[str, DeviceError]:
    """Lock every docked, unlocked module where it stands; the error of each that failed."""
    plant, plc = context.plant, context.clients.plc
    failed: dict[str, DeviceError] = {}
    for module in sorted(plant.unlocked):
        try:
            plc.lock(module)
            plc.wait_input(f"locked.{module}", True, timeout_s=context.settings.plant_timeout_s)
        except DeviceError as exc:
            failed[module] = exc
            context.note(
                f"could not lock {module} after the stop: {exc}; it is docked and unlocked",
                None,
                level="warning",
            )
            continue
        plant.unlocked.discard(module)
        context.note(
            f"{module} locked where it stands: the run stopped while it was unlocked", None
        )
    return failed


def restore_unlocked_modules(context: ControllerContext) -> None:
    """On a resume: unlock again a module the tasks before left unlocked and the stop locked.

    The resumed tasks (an adjust) expect it unlocked; the PLC unlocks it only while the
    chuck holds it.
    """
    plc = context.clients.plc
    for module in sorted(context.plant.unlocked):
        locked, _ = _locked(context, module)
        if locked:
            context.note(f"{module} was locked when the run stopped; unlocking it again", None)
            plc.unlock(module)
            plc.wait_input(f"locked.{module}", False, timeout_s=context.settings.plant_timeout_s)


def _locked(context: ControllerContext, module: str) -> tuple[bool | None, str]:
    """The module's locked sensor as the PLC reads it, or None with the reason."""
    try:
        image = context.clients.plc.image()
    except DeviceError as exc:
        return None, str(exc)
    value = image.inputs.get(f"locked.{module}")
    return (value, "") if value is not None else (None, f"the PLC has no input locked.{module}")


def modules_left(
    context: ControllerContext, failed: dict[str, DeviceError], locked_here: set[str]
) -> list[ModuleLeft]:
    """What the run leaves in the chuck: the module, its brake, the operator's action."""
    module = context.plant.docked
    if module is None:
        return []
    locked, unknown = _locked(context, module)
    undock = f'undock it (a task file with <undock module="{module}"/>) before the next run'
    if locked is True:
        why = " where it stood when the run stopped" if module in locked_here else ""
        action = f"{module} is docked and locked{why}: {undock}"
    elif isinstance(failed.get(module), EStopActive):
        action = (
            f"{module} is docked; the e-stop dropped the PLC's outputs, unlock.{module} with "
            f"them, which engages its brake: confirm locked.{module} before the chuck is "
            f"opened, then {undock}"
        )
    elif locked is False:
        reason = str(failed.get(module, "the run ended with it unlocked"))
        action = (
            f"{module} is docked and UNLOCKED ({reason}): do not open the chuck; lock it at "
            f"the PLC (output unlock.{module} off) and check locked.{module}, then {undock}"
        )
    else:
        action = (
            f"{module} is docked; whether it is locked is unknown ({unknown}): check its "
            f"locked.{module} sensor before the chuck is opened, then {undock}"
        )
    return [
        ModuleLeft(
            module=module,
            docked=True,
            locked=locked,
            locked_by_controller=module in locked_here,
            action=action,
        )
    ]
