"""The frames of the controlled point P: where it sits on the reflector and on the flange.

DESIGN.md "The compensation law": for P (a module's capto, the drill bushing, a mount),

- L = T_world_reflector (measured) · T_reflector_P,
- R = T_world_base · T_base_flange (reported) · T_flange_P,
- the robot is sent T_base_flange (command) = T_world_base⁻¹ · S · T_flange_P⁻¹.

Every fixed relation comes from the store's latest calibration when there is one, else
from the task file's ``<offset>``, else from the cell description's nominal value (thesis
6.1: the loop absorbs what the nominal gets wrong, it only converges more slowly).
T_flange_P is always T_flange_reflector · T_reflector_P, so that L and R describe the same
point even where T_reflector_P was measured directly (eq. 6.19 at docking, eq. 6.9 for
the bushing).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

from cell.celldesc import CellDescription
from cell.controller.errors import MissingRelationError
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.store import SavedPose, Store
from cell.tasks.references import References

POINTS = ("flange", "c1", "c2", "capto", "bushing", "tcp")
REFLECTOR_MOUNTS = ("c1", "c2")

_NOMINAL_WHERE = {
    "T_world_base": "[robot.base]",
    "T_flange_c1": "[robot.mounts.c1]",
    "T_flange_c2": "[robot.mounts.c2]",
    "T_flange_chuck": "[robot.mounts.chuck]",
    "T_chuck_capto": "[robot.chuck_capto]",
    "T_capto_bushing": "[drill] bushing",
    "T_capto_tcp": "[spindle] tcp",
    "T_capto_reflector": "[tracker.reflector_adapter]",
}
"""Where each nominal relation lives in the cell description."""


def reflector_capto_name(mount: str) -> str:
    """The store's name of eq. 6.19's T^C2_ext with the reflector on ``mount``: T_c2_capto."""
    return f"T_{mount}_capto"


@dataclass(frozen=True)
class Relation:
    """A fixed relation and where it came from, for reports and messages."""

    name: str
    pose: Pose
    source: str
    saved: tuple[SavedPose, ...] = ()
    """The calibrations it was computed from."""


def _compose(name: str, *parts: Relation, inverse_first: bool = False) -> Relation:
    first, *rest = parts
    pose = first.pose.inv() if inverse_first else first.pose
    for part in rest:
        pose = pose @ part.pose
    first_name = f"{first.name}⁻¹" if inverse_first else first.name
    source = " · ".join(
        [f"{first_name} ({first.source})", *(f"{p.name} ({p.source})" for p in rest)]
    )
    saved = tuple(s for p in parts for s in p.saved)
    return Relation(name, pose, source, saved)


def _calibration_source(saved: SavedPose) -> str:
    run = f", run {saved.run_id}" if saved.run_id else ""
    return f"calibration #{saved.id} of {saved.created_at:%Y-%m-%d %H:%M} UTC{run}"


class Relations:
    """The fixed relations of the cell as the controller knows them right now.

    Each lookup reads the store's latest calibration, so a ``calibrate`` or ``dock``
    earlier in the run is used by every task after it. `used` lists the calibrations
    that were read, for the run report.
    """

    def __init__(self, cell: CellDescription, references: References, store: Store) -> None:
        self.cell = cell
        self.references = references
        self.store = store
        self._used: dict[int, SavedPose] = {}

    @property
    def used(self) -> list[SavedPose]:
        return sorted(self._used.values(), key=lambda s: s.id)

    def _calibration(self, name: str) -> SavedPose | None:
        return self.store.latest_calibration(name)

    def _saved(self, name: str, saved: SavedPose) -> Relation:
        """A calibration the run relies on (the report lists it)."""
        self._used[saved.id] = saved
        return Relation(name, saved.pose, _calibration_source(saved), (saved,))

    def _nominal(self, name: str) -> PoseModel | None:
        cell = self.cell
        if name == "T_world_base":
            return cell.robot.base
        if name.startswith("T_flange_"):
            return cell.robot.mounts.get(name.removeprefix("T_flange_"))
        if name == "T_chuck_capto":
            return cell.robot.chuck_capto
        if name == "T_capto_bushing":
            return cell.drill.bushing if cell.drill is not None else None
        if name == "T_capto_tcp":
            return cell.spindle.tcp if cell.spindle is not None else None
        if name == "T_capto_reflector":
            return cell.tracker.reflector_adapter
        return None

    def find(self, name: str) -> Relation | None:
        """A relation by name: calibrated, else the task file's offset, else nominal."""
        saved = self._calibration(name)
        if saved is not None:
            return self._saved(name, saved)
        offset = self.references.offset(name)
        if offset is not None:
            return Relation(name, offset.pose.to_pose(), f"task file line {offset.sourceline}")
        nominal = self._nominal(name)
        if nominal is not None:
            return Relation(name, nominal.to_pose(), f"cell {self.cell.id!r} nominal")
        return None

    def get(self, name: str) -> Relation:
        relation = self.find(name)
        if relation is None:
            where = _NOMINAL_WHERE.get(name)
            hint = f", nor {where} in the cell description" if where else ""
            raise MissingRelationError(
                f"{name} is unknown: no calibration of it in {self.store.path}, no "
                f"<offset> for it in the task file{hint}; add one of them"
            )
        return relation

    # -- derived relations -------------------------------------------------------------
    def world_base(self) -> Relation:
        return self.get("T_world_base")

    def flange_reflector(self, mount: str) -> Relation:
        """T_flange_reflector with the reflector on ``mount`` (thesis 6.1.1's T^TCP0_Refl)."""
        _check_mount(mount)
        saved = self._calibration("T_flange_reflector")
        if saved is not None and saved.detail.get("mount", "c2") == mount:
            return self._saved("T_flange_reflector", saved)
        return _compose(
            "T_flange_reflector", self.get(f"T_flange_{mount}"), self.get("T_capto_reflector")
        )

    def reflector_capto(self, mount: str) -> Relation:
        """T_reflector_capto of a male capto clamped in the chuck (thesis eq. 6.19's T^C2_ext).

        Measured at each docking and saved as ``T_c2_capto``; until then the nominal chain
        T_flange_reflector⁻¹ · T_flange_chuck · T_chuck_capto.
        """
        _check_mount(mount)
        name = reflector_capto_name(mount)
        saved = self._calibration(name)
        if saved is not None:
            return self._saved(name, saved)
        return _compose(
            name,
            self.flange_reflector(mount),
            self.get("T_flange_chuck"),
            self.get("T_chuck_capto"),
            inverse_first=True,
        )

    def reflector_bushing(self, mount: str) -> Relation:
        """T_reflector_bushing: calibrated by eq. 6.9, else T_reflector_capto · T_capto_bushing."""
        _check_mount(mount)
        saved = self._calibration("T_reflector_bushing")
        if saved is not None and saved.detail.get("mount", "c2") == mount:
            return self._saved("T_reflector_bushing", saved)
        return _compose(
            "T_reflector_bushing", self.reflector_capto(mount), self.get("T_capto_bushing")
        )

    def reflector_tcp(self, mount: str) -> Relation:
        """T_reflector_tcp of the spindle's cutter tip: calibrated, else through its capto."""
        _check_mount(mount)
        saved = self._calibration("T_reflector_tcp")
        if saved is not None and saved.detail.get("mount", "c2") == mount:
            return self._saved("T_reflector_tcp", saved)
        return _compose("T_reflector_tcp", self.reflector_capto(mount), self.get("T_capto_tcp"))

    def chain(self, point: str, mount: str) -> PointChain:
        """The frames of ``point`` with the reflector on ``mount``."""
        if point not in POINTS:
            raise ValueError(f"unknown control point {point!r}; points: {', '.join(POINTS)}")
        world_base = self.world_base()
        flange_reflector = self.flange_reflector(mount)
        if point == "flange":
            reflector_point = Relation(
                "T_reflector_flange", flange_reflector.pose.inv(), flange_reflector.source
            )
        elif point in REFLECTOR_MOUNTS:
            reflector_point = _compose(
                f"T_reflector_{point}",
                flange_reflector,
                self.get(f"T_flange_{point}"),
                inverse_first=True,
            )
        elif point == "capto":
            reflector_point = self.reflector_capto(mount)
        elif point == "tcp":
            reflector_point = self.reflector_tcp(mount)
        else:
            reflector_point = self.reflector_bushing(mount)
        return PointChain(
            point=point,
            mount=mount,
            T_world_base=world_base.pose,
            T_reflector_P=reflector_point.pose,
            T_flange_P=flange_reflector.pose @ reflector_point.pose,
            sources={
                "T_world_base": world_base.source,
                "T_flange_reflector": flange_reflector.source,
                reflector_point.name: reflector_point.source,
            },
        )


def _check_mount(mount: str) -> None:
    if mount not in REFLECTOR_MOUNTS:
        raise ValueError(
            f"the reflector must be on c1 or c2 to measure the robot, not on {mount!r}"
        )


@dataclass(frozen=True)
class PointChain:
    """The frames that turn measurements and reports into poses of P, and S into a command."""

    point: str
    mount: str
    T_world_base: Pose
    T_reflector_P: Pose
    T_flange_P: Pose
    sources: dict[str, str] = field(default_factory=dict)

    @cached_property
    def T_base_world(self) -> Pose:
        return self.T_world_base.inv()

    @cached_property
    def T_P_flange(self) -> Pose:
        return self.T_flange_P.inv()

    def measured(self, T_world_reflector: Pose) -> Pose:
        """L = T_world_reflector · T_reflector_P."""
        return T_world_reflector @ self.T_reflector_P

    def reported(self, T_base_flange: Pose) -> Pose:
        """R = T_world_base · T_base_flange · T_flange_P."""
        return self.T_world_base @ T_base_flange @ self.T_flange_P

    def command(self, T_world_P: Pose) -> Pose:
        """T_base_flange that puts P at ``T_world_P``: T_world_base⁻¹ · S · T_flange_P⁻¹."""
        return self.T_base_world @ T_world_P @ self.T_P_flange

    def moved(self, T_base_flange: Pose, T_P_motion: Pose) -> Pose:
        """T_base_flange that moves P by ``T_P_motion`` in P's own frame, from where it is.

        A relative motion, which the robot makes accurately (thesis 4.1): docking's
        straight-in approach along the capto axis, the drill's approach and retract.
        """
        return T_base_flange @ self.T_flange_P @ T_P_motion @ self.T_P_flange
