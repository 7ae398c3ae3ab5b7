"""Checks of a task sequence before anything moves: names, modules, the dock/unlock/lock/undock
order, where the reflector and the tool are, and whether the robot reaches every target.

The checks walk the sequence in order, carrying the plant state each task leaves
behind. A sequence starts with every module locked and undocked; where the
reflector sits and what the chuck holds are known only once a message's
``simulate`` action says so, and are not checked before.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

from pydantic import BaseModel

from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.kinematics import JointLimitError, UnreachableError
from cell.pose_model import PoseModel
from cell.reachability import InverseKinematics, reach_problem
from cell.store import Store
from cell.tasks import limits
from cell.tasks.fields import RefKind, ref_of, xml_name
from cell.tasks.model import CompensatedTask, TaskModel
from cell.tasks.plant import ROBOT_MOUNTS, SimAction
from cell.tasks.references import KNOWN_OFFSETS
from cell.tasks.sequence import TaskSequence

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a task file, at a line: ``file:line: message``."""

    file: str
    line: int
    message: str
    severity: Severity = "error"

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        prefix = "warning: " if self.severity == "warning" else ""
        return f"{where}: {prefix}{self.message}"


@dataclass(frozen=True)
class Environment:
    """What is known about the cell when a sequence is checked.

    ``offsets`` and ``locations`` are the latest calibrations and probed
    locations from the store, which take precedence over a file's nominal
    offsets and the cell description's mounts. Without ``T_world_base`` or
    ``inverse_kinematics`` the reach of targets is not checked, and the check
    says so in a warning.
    """

    cell: CellDescription
    T_world_base: Pose | None = None
    T_world_base_source: str = ""
    offsets: Mapping[str, Pose] = field(default_factory=dict)
    locations: Mapping[str, Pose] = field(default_factory=dict)
    inverse_kinematics: InverseKinematics | None = None

    @classmethod
    def for_cell(
        cls,
        cell: CellDescription,
        store: Store | None = None,
        inverse_kinematics: InverseKinematics | None = None,
    ) -> Environment:
        """The cell as the store knows it: the latest calibrations and probed locations."""
        T_world_base, source = None, ""
        offsets: dict[str, Pose] = {}
        locations: dict[str, Pose] = {}
        if store is not None:
            calibrations = store.latest_all("calibration")
            base = calibrations.pop("T_world_base", None)
            if base is not None:
                T_world_base = base.pose
                run = f", run {base.run_id}" if base.run_id else ""
                source = f"calibration #{base.id} of {base.created_at:%Y-%m-%d %H:%M} UTC{run}"
            offsets = {name: saved.pose for name, saved in calibrations.items()}
            locations = {name: saved.pose for name, saved in store.latest_all("location").items()}
        if T_world_base is None and cell.robot.base is not None:
            T_world_base = cell.robot.base.to_pose()
            source = f"cell {cell.id!r} nominal [robot.base]"
        return cls(cell, T_world_base, source, offsets, locations, inverse_kinematics)


class ModuleCondition(StrEnum):
    FREE = "free"  # locked where it stands, not docked
    DOCKED = "docked"  # held by the chuck, locked
    UNLOCKED = "unlocked"  # held by the chuck, unlocked: it moves with the robot


@dataclass
class _Saved:
    line: int
    target: str


class SequenceState:
    """The plant as the sequence leaves it after each task, and the problems found.

    Task models call these methods from their `TaskModel.check`; each records a
    problem against the task's line instead of raising, so that one pass finds
    every problem.
    """

    def __init__(
        self,
        sequence: TaskSequence,
        environment: Environment,
        unreadable: frozenset[str] = frozenset(),
    ) -> None:
        self.sequence = sequence
        self.environment = environment
        self.unreadable = unreadable
        self.problems: list[Problem] = []
        self.modules = {m.id: ModuleCondition.FREE for m in environment.cell.modules}
        self.changed_at: dict[str, int] = {}
        self.docked: str | None = None
        self.tool: Literal["unknown", "none", "drill", "spindle"] = "unknown"
        self.tool_line = 0
        self.reflector: str | None = None
        self.reflector_line = 0
        self.saved: dict[str, _Saved] = {}
        self.uncertainties: list[limits.PlannedUncertainty] = []
        """U(P) at each compensated task's planned pose, as `require_decidable` found it."""
        self._noted: set[str] = set()

    # -- problems ------------------------------------------------------------------------
    def error(self, where: TaskModel | int, message: str) -> None:
        self._add(where, message, "error")

    def warning(self, where: TaskModel | int, message: str) -> None:
        self._add(where, message, "warning")

    def _add(self, where: TaskModel | int, message: str, severity: Severity) -> None:
        line = where if isinstance(where, int) else where.sourceline
        self.problems.append(Problem(str(self.sequence.source), line, message, severity))

    def _note_once(self, key: str, where: TaskModel, message: str) -> None:
        if key not in self._noted:
            self._noted.add(key)
            self.warning(where, message)

    note_once = _note_once

    # -- names -----------------------------------------------------------------------
    def known_locations(self) -> list[str]:
        names = [loc.id for loc in self.sequence.references.locations]
        names += [n for n in self.saved if n not in names]
        names += [n for n in self.environment.locations if n not in names]
        return names

    def location_pose(self, name: str) -> Pose | None:
        """The pose of a location, or None while it is known only once a probe has run."""
        location = self.sequence.references.location(name)
        if location is not None:
            return location.pose.to_pose()
        if name in self.saved:
            return None
        return self.environment.locations.get(name)

    def target_pose(
        self, task: TaskModel, name: str | None, inline: PoseModel | None, attribute: str
    ) -> Pose | None:
        """The world target of a task given either by name or by an inline pose."""
        if (name is None) == (inline is None):
            both = "both" if name is not None else "neither"
            self.error(
                task,
                f'{task.label} has {both} {attribute}="..." and an inline <position>: '
                "give exactly one of them",
            )
            return None
        if inline is not None:
            return inline.to_pose()
        assert name is not None
        return self.location_pose(name)

    def check_names(self, task: TaskModel) -> None:
        """Every module, frame and location a task names exists (any task type)."""
        for attribute, kind, value, line in _named(task):
            self._check_name(task, attribute, kind, value, line)

    def _check_name(
        self, task: TaskModel, attribute: str, kind: RefKind, value: str, line: int
    ) -> None:
        cell = self.environment.cell
        modules = [m.id for m in cell.modules]
        frames = [cell.drill_frame.id] if cell.drill_frame is not None else []
        fixtures = modules + frames
        choices = {
            RefKind.MODULE: ("module", modules),
            RefKind.FRAME: ("drill frame", frames),
            RefKind.FIXTURE: ("module or drill frame", fixtures),
            RefKind.BODY: ("body", [*ROBOT_MOUNTS, *fixtures]),
        }
        if value in self.unreadable:
            return  # its definition could not be read, and says why
        if kind is RefKind.LOCATION:
            if value in self.known_locations():
                return
            later = next((t for t in self.sequence.tasks if value in t.saved_locations()), None)
            if later is not None:
                self.error(
                    line,
                    f"{task.label} refers to location {value!r} ({attribute}=), which is "
                    f"saved only by the probe at line {later.sourceline}, after this task: "
                    "move the probe before it",
                )
                return
            defined = ", ".join(self.known_locations()) or "none"
            self.error(
                line,
                f"{task.label} refers to location {value!r} ({attribute}=), which is not "
                f"defined in <references> nor saved by an earlier probe; defined: {defined}",
            )
            return
        what, names = choices[kind]
        if value not in names:
            known = ", ".join(names) or "none"
            self.error(
                line,
                f"{task.label} refers to {what} {value!r} ({attribute}=), which is not in "
                f"cell {cell.id!r}; known: {known} (choose the cell with --cell)",
            )

    def save(self, task: TaskModel, name: str, target: str) -> None:
        clash = self.sequence.references.location(name)
        if clash is not None:
            self.error(
                task,
                f"{task.label} saves {name!r}, the id of the <location> at line "
                f"{clash.sourceline}: choose another save-as name",
            )
        self.saved[name] = _Saved(task.sourceline, target)

    def require_reference_of(self, task: TaskModel, name: str, module: str) -> None:
        """A location named for a module is that module's, not another's."""
        location = self.sequence.references.location(name)
        owner, where = None, ""
        if location is not None and location.module is not None:
            owner, where = location.module, f"the <location> at line {location.sourceline}"
        elif name in self.saved and self.saved[name].target in self.modules:
            owner, where = self.saved[name].target, f"the probe at line {self.saved[name].line}"
        if owner is not None and owner != module:
            self.error(
                task,
                f"{task.label} uses {name!r} for module {module!r}, but {where} makes it "
                f"the location of {owner!r}: name {module!r}'s own location",
            )

    # -- the reflector and the tool ------------------------------------------------------
    def apply(self, task: TaskModel, action: SimAction) -> None:
        line = action.sourceline or task.sourceline
        if action.action == "mount-reflector":
            if action.body is None:
                self.error(line, 'mount-reflector needs body="..." (c1, c2, a module or frame)')
                return
            self.reflector, self.reflector_line = action.body, line
        elif action.action == "mount-tool":
            if action.tool is None:
                self.error(line, 'mount-tool needs tool="drill" or tool="spindle"')
                return
            if self.docked is not None:
                self.error(
                    line,
                    f"cannot mount the {action.tool} while the chuck holds module "
                    f"{self.docked!r}: undock it first",
                )
            self.tool, self.tool_line = action.tool, line
        else:
            self.tool, self.tool_line = "none", line

    def require_reflector_on(self, task: TaskModel, body: str) -> None:
        if self.reflector is not None and self.reflector != body:
            self.error(
                task,
                f"{task.label} needs the reflector on {body}, but line {self.reflector_line} "
                f"put it on {self.reflector}: add a <message> with <simulate "
                f'action="mount-reflector" body="{body}"/> before it',
            )

    def require_reflector_on_robot(self, task: TaskModel) -> None:
        if self.reflector is not None and self.reflector not in ROBOT_MOUNTS:
            self.error(
                task,
                f"{task.label} measures the robot, but line {self.reflector_line} put the "
                f"reflector on {self.reflector}: add a <message> that mounts it on c1 or c2",
            )

    def require_point_available(self, task: TaskModel, point: str) -> None:
        tool = {"bushing": "drill", "tcp": "spindle"}.get(point)
        if tool is None:
            return
        what = {"drill": "the drill bushing", "spindle": "the spindle's cutter tip"}[tool]
        mount = f'<simulate action="mount-tool" tool="{tool}"/>'
        if self.docked is not None:
            self.error(
                task,
                f"{task.label} controls {what}, but the chuck holds module "
                f"{self.docked!r}: undock it and mount the {tool} first",
            )
        elif self.tool == "none":
            self.error(
                task,
                f"{task.label} controls {what}, but line {self.tool_line} emptied "
                f"the chuck: add a <message> with {mount}",
            )
        elif self.tool not in ("unknown", tool):
            self.error(
                task,
                f"{task.label} controls {what}, but line {self.tool_line} put the "
                f"{self.tool} in the chuck: add a <message> with {mount}",
            )

    # -- modules -------------------------------------------------------------------
    def _module(self, module: str) -> ModuleCondition | None:
        return self.modules.get(module)  # None: an unknown module, already reported

    def _since(self, module: str) -> str:
        line = self.changed_at.get(module)
        return f" (line {line})" if line else ""

    def require_robot_free_to_move(self, task: TaskModel, carry_unlocked: bool = False) -> None:
        """Nothing docked, or (``carry_unlocked``) only an unlocked module that moves along.

        A robot that moves against a locked module fights its clamps.
        """
        if self.docked is None:
            return
        condition = self.modules[self.docked]
        if condition is ModuleCondition.UNLOCKED:
            if carry_unlocked:
                return
            hint = f'to move it, use <adjust module="{self.docked}">'
        else:
            hint = "unlock it to move it, or undock it"
        self.error(
            task,
            f"{task.label} moves the robot while it holds module {self.docked!r}, "
            f"{condition.value}{self._since(self.docked)}: {hint}",
        )

    def require_module_moving(self, task: TaskModel, module: str) -> None:
        condition = self._module(module)
        if condition is None or condition is ModuleCondition.UNLOCKED:
            return
        if condition is ModuleCondition.FREE:
            self.error(task, f"{task.label} moves module {module!r}, which is not docked: dock it")
        else:
            self.error(
                task,
                f"{task.label} moves module {module!r}, which is docked but locked"
                f'{self._since(module)}: add <unlock module="{module}"/> before it',
            )

    def dock(self, task: TaskModel, module: str) -> None:
        condition = self._module(module)
        if condition is None:
            return
        if self.docked is not None:
            self.error(
                task,
                f"{task.label} docks {module!r}, but the chuck holds {self.docked!r}"
                f"{self._since(self.docked)}: undock it first",
            )
            return
        if self.tool in ("drill", "spindle"):
            self.error(
                task,
                f"{task.label} docks {module!r}, but line {self.tool_line} put the "
                f"{self.tool} in the chuck: add a <message> with <simulate "
                'action="unmount-tool"/> before it',
            )
        self.modules[module] = ModuleCondition.DOCKED
        self.changed_at[module] = task.sourceline
        self.docked = module

    def unlock(self, task: TaskModel, module: str) -> None:
        condition = self._module(module)
        if condition is ModuleCondition.FREE:
            self.error(
                task,
                f"{task.label}: {module!r} is not docked; the PLC unlocks a module only while "
                f'the chuck holds it: add <dock module="{module}"/> before it',
            )
        elif condition is ModuleCondition.UNLOCKED:
            self.error(
                task,
                f"{task.label}: {module!r} is already unlocked{self._since(module)}",
            )
        elif condition is ModuleCondition.DOCKED:
            self.modules[module] = ModuleCondition.UNLOCKED
            self.changed_at[module] = task.sourceline

    def lock(self, task: TaskModel, module: str) -> None:
        condition = self._module(module)
        if condition is ModuleCondition.UNLOCKED:
            self.modules[module] = ModuleCondition.DOCKED
            self.changed_at[module] = task.sourceline
        elif condition is not None:
            state = "is not docked" if condition is ModuleCondition.FREE else "is already locked"
            self.error(
                task,
                f"{task.label}: {module!r} {state}{self._since(module)}; a lock follows an "
                "unlock of a docked module",
            )

    def undock(self, task: TaskModel, module: str) -> None:
        condition = self._module(module)
        if condition is ModuleCondition.DOCKED:
            self.modules[module] = ModuleCondition.FREE
            self.changed_at[module] = task.sourceline
            self.docked = None
        elif condition is ModuleCondition.UNLOCKED:
            self.error(
                task,
                f"{task.label}: {module!r} is still unlocked{self._since(module)}; the PLC "
                f'will not release an unlocked module: add <lock module="{module}"/> before it',
            )
        elif condition is ModuleCondition.FREE:
            self.error(task, f"{task.label}: {module!r} is not docked, so it cannot be undocked")

    def finish(self) -> None:
        last = self.sequence.tasks[-1].sourceline if self.sequence.tasks else 0
        for module, condition in self.modules.items():
            if condition is ModuleCondition.UNLOCKED:
                self.error(
                    last,
                    f"the sequence ends with module {module!r} unlocked{self._since(module)}: "
                    f'add <lock module="{module}"/> and <undock module="{module}"/>',
                )
            elif condition is ModuleCondition.DOCKED:
                self.warning(
                    last,
                    f"the sequence ends with module {module!r} docked{self._since(module)}",
                )

    # -- the drill frame -----------------------------------------------------------------
    def hole_pose(
        self, task: TaskModel, frame_id: str, hole_id: str, located_by: str | None
    ) -> Pose | None:
        """T_world_hole: the bushing target, from CAD or from a probe of the frame's capto."""
        references = self.sequence.references
        frame = references.drill_frame(frame_id)
        if frame is None:
            defined = ", ".join(f.id for f in references.drill_frames) or "none"
            self.error(
                task,
                f"{task.label} drills in frame {frame_id!r}, which has no <drill-frame> in "
                f"<references>, so its holes are unknown; defined: {defined}",
            )
            return None
        hole = frame.hole(hole_id)
        if hole is None:
            defined = ", ".join(h.id for h in frame.holes) or "none"
            self.error(
                task,
                f"{task.label} drills hole {hole_id!r}, which is not in <drill-frame "
                f'id="{frame_id}"> (line {frame.sourceline}); holes: {defined}',
            )
            return None
        if located_by is None:
            return frame.T_world_hole(hole)
        calibrated = self.environment.offsets.get("T_capto_frame")  # eq. 6.14, calibrated
        if frame.capto is None and calibrated is None:
            self.error(
                task,
                f"{task.label} locates frame {frame_id!r} by {located_by!r}, but its "
                f"<drill-frame> (line {frame.sourceline}) has no <capto> and the store no "
                "calibration of T_capto_frame: add T_frame_capto or run calibrate-frame",
            )
            return None
        T_world_capto = self.location_pose(located_by)
        if T_world_capto is None:
            return None
        if calibrated is None:
            assert frame.capto is not None
            calibrated = frame.capto.to_pose().inv()
        return frame.T_world_hole(hole, T_world_capto @ calibrated)

    # -- reach ---------------------------------------------------------------------
    def T_flange(self, point: str) -> Pose | None:
        """T_flange_<point>: calibrated, else from the file, else the cell description."""
        names = _OFFSET_CHAINS[point]
        offsets = [self._offset(name) for name in names]
        if any(offset is None for offset in offsets):
            return None
        T_flange_point = Pose.identity()
        for offset in offsets:
            T_flange_point = T_flange_point @ offset  # type: ignore[operator]
        return T_flange_point

    def _offset(self, name: str) -> Pose | None:
        if name in self.environment.offsets:
            return self.environment.offsets[name]
        offset = self.sequence.references.offset(name)
        if offset is not None:
            return offset.pose.to_pose()
        cell = self.environment.cell
        mount = name.removeprefix("T_flange_")
        if mount != name and mount in cell.robot.mounts:
            return cell.robot.mounts[mount].to_pose()
        nominal = {
            "T_chuck_capto": cell.robot.chuck_capto,
            "T_capto_bushing": cell.drill.bushing if cell.drill is not None else None,
            "T_capto_tcp": cell.spindle.tcp if cell.spindle is not None else None,
            "T_capto_reflector": cell.tracker.reflector_adapter,
        }.get(name)
        return nominal.to_pose() if nominal is not None else None

    def offset(self, name: str) -> Pose | None:
        """A relation by name: calibrated, else the file's offset, else the cell's nominal."""
        return self._offset(name)

    # -- limits: travel, the joints while docked, decidable tolerances (cell.tasks.limits) --
    def require_within_travel(
        self, task: TaskModel, module: str, target: Pose | None, what: str
    ) -> bool:
        """A module's capto at ``target`` within its travel; False after an error."""
        if target is None or self._module(module) is None:
            return True
        return limits.require_within_travel(self, task, module, target, what)

    def require_joints_while_docked(
        self, task: TaskModel, module: str, target: Pose | None, point: str
    ) -> None:
        if target is not None and self._module(module) is not None:
            limits.require_joints_while_docked(self, task, module, target, point)

    def require_decidable(
        self, task: CompensatedTask, target: Pose | None, point: str, where: str
    ) -> None:
        """The tolerances are ones the tracker can decide at ``target`` (U(P))."""
        if target is not None:
            limits.require_decidable(self, task, target, point, where)

    def carried_module(self) -> str | None:
        """The docked, unlocked module a motion of the robot carries along, if any."""
        if self.docked is not None and self.modules[self.docked] is ModuleCondition.UNLOCKED:
            return self.docked
        return None

    def planned_capto(self, module: str, location: str | None) -> Pose | None:
        """Where a module's capto will be: its location if known, else where it is installed."""
        pose = self.location_pose(location) if location is not None else None
        if pose is not None or self._module(module) is None:
            return pose
        spec = self.environment.cell.module(module)
        return spec.capto.to_pose() if spec.capto is not None else None

    def require_reachable(
        self, task: TaskModel, what: str, T_world_point: Pose, point: str
    ) -> None:
        env = self.environment
        if env.inverse_kinematics is None:
            self._note_once(
                "ik", task, "reach and joint limits not checked: no inverse kinematics available"
            )
            return
        if env.T_world_base is None:
            self._note_once(
                "base",
                task,
                "reach and joint limits not checked: T_world_base is unknown (no calibration "
                "in the store and no nominal placement in the cell description)",
            )
            return
        T_flange_point = self.T_flange(point)
        if T_flange_point is None:
            missing = [n for n in _OFFSET_CHAINS[point] if self._offset(n) is None]
            hint = "; ".join(f"{n}: {KNOWN_OFFSETS[n]}" for n in missing)
            self._note_once(
                f"offset-{point}",
                task,
                f"reach of targets for {point} not checked: {' and '.join(missing)} in neither "
                f"<references>, the store nor the cell description ({hint})",
            )
            return
        problem = reach_problem(
            env.inverse_kinematics, env.T_world_base, T_world_point, T_flange_point
        )
        if problem is not None:
            at = self._lengths(*T_world_point.position)
            self.error(
                task,
                f"{task.label}: {what} for {point}, at ({at}) in world, is out of the robot's "
                f"reach: {self._why(problem)} (T_world_base from "
                f"{env.T_world_base_source or 'the environment'}); move the target, or "
                "recalibrate if the robot was moved",
            )

    def _lengths(self, *metres: float) -> str:
        """Lengths in the file's unit: ``1.0, 2.5 mm``."""
        if self.sequence.length_unit == "mm":
            return ", ".join(f"{m * 1e3:.1f}" for m in metres) + " mm"
        return ", ".join(f"{m:.4f}" for m in metres) + " m"

    def _angle(self, radians: float) -> str:
        """An angle in the file's unit."""
        if self.sequence.angle_unit == "deg":
            return f"{math.degrees(radians):.2f}°"
        return f"{radians:.4f} rad"

    def _why(self, problem: ValueError) -> str:
        """The kinematics' reason, in the file's units where the arm says it in numbers."""
        if isinstance(problem, UnreachableError) and problem.wrist_distance_m is not None:
            reach = ""
            if problem.reach_m is not None:
                lo, hi = problem.reach_m
                reach = f"; the arm reaches {self._lengths(lo)} to {self._lengths(hi)}"
            return (
                f"the wrist centre would be {self._lengths(problem.wrist_distance_m)} from "
                f"axis 2{reach}"
            )
        if (
            isinstance(problem, JointLimitError)
            and problem.axis is not None
            and problem.value_rad is not None
            and problem.limit_rad is not None
        ):
            side = "below its lower" if problem.value_rad < problem.limit_rad else "above its upper"
            text = (
                f"axis {problem.axis} would be at {self._angle(problem.value_rad)}, {side} "
                f"limit {self._angle(problem.limit_rad)}"
            )
            if problem.range_rad is not None:
                lo, hi = problem.range_rad
                text += f" (range {self._angle(lo)} to {self._angle(hi)})"
            return f"{text}, in every configuration that reaches it"
        return str(problem)


_OFFSET_CHAINS = {
    "flange": (),
    "c1": ("T_flange_c1",),
    "c2": ("T_flange_c2",),
    "capto": ("T_flange_chuck", "T_chuck_capto"),
    "bushing": ("T_flange_chuck", "T_chuck_capto", "T_capto_bushing"),
    "tcp": ("T_flange_chuck", "T_chuck_capto", "T_capto_tcp"),
}
"""T_flange_<point> as a chain of offsets, composed from the flange outwards."""


def _named(model: BaseModel, line: int | None = None) -> Iterator[tuple[str, RefKind, str, int]]:
    """(XML name, kind, value, line) of every reference-typed field, nested ones too."""
    own_line = getattr(model, "sourceline", 0) or line or 0
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        kind = ref_of(info)
        if kind is not None and isinstance(value, str):
            yield xml_name(name, info), kind, value, own_line
        items = value if isinstance(value, tuple | list) else (value,)
        for item in items:
            if isinstance(item, BaseModel) and not isinstance(item, PoseModel):
                yield from _named(item, own_line)


def check_sequence(
    sequence: TaskSequence,
    environment: Environment,
    plant_state: bool = True,
    unreadable: frozenset[str] = frozenset(),
) -> list[Problem]:
    """Every problem of a sequence, in file order; no errors means it can run.

    ``plant_state=False`` checks only ids and names, for a sequence that lost
    tasks it could not read: its docking order would be wrong for that reason.
    ``unreadable`` are names the file defines in elements that could not be
    read; they are not reported again as undefined.
    """
    return sorted(
        walk_sequence(sequence, environment, plant_state, unreadable).problems,
        key=lambda p: p.line,
    )


def walk_sequence(
    sequence: TaskSequence,
    environment: Environment,
    plant_state: bool = True,
    unreadable: frozenset[str] = frozenset(),
) -> SequenceState:
    """`check_sequence`'s walk: the state it leaves, with its problems (in walk order) and
    the U(P) it found at each compensated task's planned pose."""
    state = SequenceState(sequence, environment, unreadable)
    seen: dict[str, int] = {}
    for task in sequence.tasks:
        if task.id is not None:
            if task.id in seen:
                state.error(
                    task,
                    f"duplicate task id {task.id!r} (first at line {seen[task.id]}): "
                    "give each task its own id",
                )
            else:
                seen[task.id] = task.sourceline
    _check_reference_ids(state)
    for task in sequence.tasks:
        before = len(state.problems)
        state.check_names(task)
        if plant_state and not any(p.severity == "error" for p in state.problems[before:]):
            task.check(state)
        for name, target in task.saved_locations().items():
            state.save(task, name, target)
    if plant_state:
        state.finish()
    return state


def _check_reference_ids(state: SequenceState) -> None:
    references = state.sequence.references
    groups: list[tuple[str, list[tuple[str, int]]]] = [
        ("location", [(x.id, x.sourceline) for x in references.locations]),
        ("drill frame", [(x.id, x.sourceline) for x in references.drill_frames]),
        ("offset", [(x.name, x.sourceline) for x in references.offsets]),
    ]
    groups += [
        (f"hole of {f.id!r}", [(h.id, h.sourceline) for h in f.holes])
        for f in references.drill_frames
    ]
    for what, items in groups:
        first: dict[str, int] = {}
        for name, line in items:
            if name in first:
                state.error(
                    line,
                    f"duplicate {what} {name!r} (first at line {first[name]}): "
                    "each needs its own id",
                )
            else:
                first[name] = line
    for offset in references.offsets:
        if offset.name not in KNOWN_OFFSETS:
            state.error(
                offset.sourceline,
                f"offset {offset.name} is not one the cell uses; known: "
                + ", ".join(KNOWN_OFFSETS),
            )
