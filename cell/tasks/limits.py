"""Checks before a run that a task stays within what the cell can do: a module's travel, the
robot's joints while it holds one, and tolerances the tracker can decide (U(P)).

`SequenceState` calls these for the task models; each records problems against the task's
line, in the file's units, and never raises.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cell.geometry import Pose
from cell.tasks.model import CompensatedTask, TaskModel
from cell.travel import describe, format_angle, format_length, joint_excess, module_excess
from cell.uncertainty import (
    WINDOW_STEP_S,
    PointUncertainty,
    TrackerModel,
    choose_window,
    datasheet,
    point_uncertainty,
)

if TYPE_CHECKING:
    from cell.tasks.checks import SequenceState

__all__ = [
    "PlannedUncertainty",
    "installed_capto",
    "require_decidable",
    "require_joints_while_docked",
    "require_within_travel",
    "uncertainty_at",
]


@dataclass(frozen=True)
class PlannedUncertainty:
    """U(P) of one compensated task at its planned pose, as the checks found it."""

    task: CompensatedTask
    where: str
    point: str
    uncertainty: PointUncertainty
    model: TrackerModel


LONGEST_SUGGESTED_WINDOW_S = 10.0
"""A window the checks may suggest: the thesis's whole 10 s adjustment (8.2) at most."""


def installed_capto(state: SequenceState, task: TaskModel, module: str) -> Pose | None:
    """The module's installed T_world_capto (the cell description), noting once if unknown."""
    spec = state.environment.cell.module(module)
    if spec.capto is None:
        state.note_once(
            f"installed-{module}",
            task,
            f"travel of {module!r} not checked: the cell description gives no installed "
            "capto for it ([[modules]] capto)",
        )
        return None
    return spec.capto.to_pose()


def require_within_travel(
    state: SequenceState, task: TaskModel, module: str, target: Pose, what: str
) -> bool:
    """The module's capto at ``target`` is within its travel; False (an error) if not."""
    installed = installed_capto(state, task, module)
    if installed is None:
        return True
    spec = state.environment.cell.module(module)
    excess = module_excess(installed, target, spec.travel_range)
    if not excess:
        return True
    sequence = state.sequence
    hint = ""
    if sequence.angle_unit == "deg" and any(e.angular and abs(e.value) > 0.5 for e in excess):
        hint = '; the file says angle-unit="deg": are its angles in radians?'
    elif sequence.length_unit == "m" and any(not e.angular for e in excess):
        hint = '; the file says length-unit="m": are its lengths in millimetres?'
    state.error(
        task,
        f"{task.label}: {what} takes {module} beyond its travel about its installed pose: "
        f"{describe(excess, sequence.length_unit, sequence.angle_unit)} (travel of a "
        f"{spec.kind}, cell {state.environment.cell.id!r}){hint}; check the target",
    )
    return False


def require_joints_while_docked(
    state: SequenceState, task: TaskModel, module: str, target: Pose, point: str
) -> None:
    """The robot reaches ``target`` without turning an axis beyond its docked excursion."""
    env = state.environment
    installed = installed_capto(state, task, module)
    T_flange_point = state.T_flange(point)
    if (
        installed is None
        or env.inverse_kinematics is None
        or env.T_world_base is None
        or T_flange_point is None
    ):
        return  # reach is noted where it cannot be checked
    base_world = env.T_world_base.inv()
    try:
        docked = env.inverse_kinematics(base_world @ installed @ T_flange_point.inv())
        there = env.inverse_kinematics(base_world @ target @ T_flange_point.inv())
    except ValueError:
        return  # out of reach: reported by the reach check
    if docked is None or there is None:
        return  # an inverse kinematics that checks reach only
    limits = env.cell.robot.docked_joint_excursion_rad
    excess = joint_excess(np.asarray(docked), np.asarray(there), limits)
    if excess:
        state.error(
            task,
            f"{task.label}: holding {module}, the robot would turn "
            f"{describe(excess, angle_unit=state.sequence.angle_unit)} from where it docks "
            f"(robot.docked_joint_excursion_rad of cell {env.cell.id!r}); check the target",
        )


def _model(state: SequenceState, task: TaskModel) -> TrackerModel | None:
    tracker = state.environment.cell.tracker
    try:
        return datasheet(tracker.model)
    except ValueError as exc:
        state.note_once("tracker-model", task, f"tolerances not checked against U(P): {exc}")
        return None


def _reflector_point(state: SequenceState, point: str) -> Pose | None:
    """T_reflector_P as the chain will assume it, with the reflector on its robot mount."""
    mount = state.reflector if state.reflector in ("c1", "c2") else "c2"
    offsets = state.environment.offsets
    if point == "capto" and f"T_{mount}_capto" in offsets:
        return offsets[f"T_{mount}_capto"]
    T_flange_reflector = offsets.get("T_flange_reflector")
    if T_flange_reflector is None:
        parts = [state.offset(f"T_flange_{mount}"), state.offset("T_capto_reflector")]
        if parts[0] is None or parts[1] is None:
            return None
        T_flange_reflector = parts[0] @ parts[1]
    T_flange_P = state.T_flange(point)
    return None if T_flange_P is None else T_flange_reflector.inv() @ T_flange_P


def uncertainty_at(
    state: SequenceState, task: CompensatedTask, target: Pose, point: str
) -> tuple[PointUncertainty, TrackerModel, Pose, Pose] | None:
    """U(P) of one window at the planned pose, or None where it cannot be known."""
    model = _model(state, task)
    T_reflector_P = _reflector_point(state, point)
    if model is None or T_reflector_P is None:
        return None
    window = task.window_s if task.window_s is not None else choose_window(model)
    T_world_reflector = target @ T_reflector_P.inv()
    try:
        u = point_uncertainty(model, T_world_reflector, T_reflector_P, window)
    except ValueError:
        return None
    return u, model, T_world_reflector, T_reflector_P


def _window_for(
    model: TrackerModel, T_world_reflector: Pose, T_reflector_P: Pose, a_p: float, a_r: float
) -> float | None:
    """The shortest window whose repeatability is within both tolerances, if there is one."""
    steps = round(LONGEST_SUGGESTED_WINDOW_S / WINDOW_STEP_S)
    for i in range(1, steps + 1):
        window = round(i * WINDOW_STEP_S, 10)
        u = point_uncertainty(model, T_world_reflector, T_reflector_P, window)
        if u.repeat_position_m <= a_p and (u.repeat_rotation_rad or 0.0) <= a_r:
            return window
    return None


def require_decidable(
    state: SequenceState, task: CompensatedTask, target: Pose, point: str, where: str
) -> None:
    """The task's tolerances are ones the tracker can decide at ``target`` (thesis 4.6).

    Simple acceptance needs a_p and a_r at least the repeatability part of U(P), or the
    loop chases noise; below the whole U(P) a pass says only what the tracker saw (a
    warning). Guarded acceptance needs a > U(P), or nothing can ever be accepted.
    """
    found = uncertainty_at(state, task, target, point)
    if found is None:
        return
    u, model, T_world_reflector, T_reflector_P = found
    state.uncertainties.append(PlannedUncertainty(task, where, point, u, model))
    seq = state.sequence
    a_p, a_r = task.position_tolerance_m, task.rotation_tolerance_rad
    u_r, rep_r = u.rotation_rad or 0.0, u.repeat_rotation_rad or 0.0

    def pair(position: float, rotation: float) -> str:
        return (
            f"{format_length(position, seq.length_unit)} / {format_angle(rotation, seq.angle_unit)}"
        )

    tolerance = pair(a_p, a_r)
    context = (
        f"at {where} ({u.range_m:.2f} m from the tracker, {point} "
        f"{u.lever_m * 1e3:.0f} mm from the reflector, {u.window_s:g} s window, {model.model})"
    )
    if task.decision_rule == "guarded":
        if a_p <= u.position_m or a_r <= u_r:
            state.error(
                task,
                f"{task.label}: guarded acceptance (ε + U ≤ a) can never accept "
                f"±{tolerance}: U(P) = ±{pair(u.position_m, u_r)} (k = 2) {context}; widen "
                "the tolerance beyond U(P), or accept by the simple rule "
                '(decision-rule="simple")',
            )
        return
    if a_p < u.repeat_position_m or a_r < rep_r:
        window = _window_for(model, T_world_reflector, T_reflector_P, a_p, a_r)
        longer = (
            f", or average longer: window={window:g} would make it decidable"
            if window is not None and window > u.window_s
            else ""
        )
        state.error(
            task,
            f"{task.label}: the cell cannot decide ±{tolerance}: the tracker repeats to "
            f"±{pair(u.repeat_position_m, rep_r)} (k = 2) {context}, so the loop would chase "
            f"its noise and not converge; widen the tolerance{longer}",
        )
        return
    if a_p < u.position_m or a_r < u_r:
        state.warning(
            task,
            f"{task.label}: ±{tolerance} is within U(P) = ±{pair(u.position_m, u_r)} (k = 2) "
            f"{context}: a pass by the simple rule (ε ≤ a, thesis 4.6) says the tracker saw "
            f'{point} within tolerance, not that it is; decision-rule="guarded" needs a '
            "tolerance beyond U(P)",
        )
