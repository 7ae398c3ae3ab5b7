"""The frames of the controlled point P: where it sits on the reflector and on the flange.

DESIGN.md "The compensation law": for P (a module's capto, the drill bushing, a mount),

- L = T_world_reflector (measured) · T_reflector_P,
- R = T_world_base · T_base_flange (reported) · T_flange_P,
- the robot is sent T_base_flange (command) = T_world_base⁻¹ · S · T_flange_P⁻¹.

Every fixed relation comes from the store's latest calibration when there is one, else
from the task file's ``<offset>``, else from the cell description's nominal value.
T_flange_P is always T_flange_reflector · T_reflector_P, so that L and R describe the same
point even where T_reflector_P was measured directly (eq. 6.19, eq. 6.9 for the bushing).

The loop absorbs what T_world_base and T_flange_reflector get wrong (thesis 6.1: it only
converges more slowly), but not what T_reflector_P gets wrong: the tracker cannot see those
relations, so their error is where the part ends up. Each relation a calibration task
measures (`CALIBRATED_BY`) is therefore either calibrated or *nominal*, and `Relations`
records which for the report; a run that would use a nominal one is refused before it
starts unless the operator allows it (`cell execute --allow-nominal`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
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


CALIBRATED_BY = {
    "T_world_base": "calibrate",
    "T_flange_reflector": "calibrate",
    "T_capto_reflector": "calibrate-adapter",
    "T_c1_capto": "calibrate-chuck",
    "T_c2_capto": "calibrate-chuck",
    "T_reflector_bushing": "calibrate-bushing",
    "T_capto_frame": "calibrate-frame",
}
"""The relations a calibration task measures, and the task element that does (thesis ch. 6)."""

DEPTH_TOLERANCE_M = 1e-5
"""A bushing calibration holds for holes of its depth (thesis 6.2: the sleeve is screwed in
or out for another depth, and the bushing must then be measured again)."""


@dataclass(frozen=True)
class Need:
    """A calibrated relation a task needs: its name and what the calibration must fit."""

    name: str
    mount: str | None = None
    depth_m: float | None = None
    frame: str | None = None

    def matches(self, saved: SavedPose) -> str | None:
        """Why ``saved`` does not serve this need, or None if it does."""
        detail = saved.detail
        if self.mount is not None and detail.get("mount", "c2") != self.mount:
            return f"it was calibrated with the reflector on {detail.get('mount', 'c2')}"
        if self.frame is not None and detail.get("frame", self.frame) != self.frame:
            return f"it was calibrated for drill frame {detail.get('frame')}"
        if self.depth_m is not None:
            depth = detail.get("depth_m")
            if depth is None or abs(float(depth) - self.depth_m) > DEPTH_TOLERANCE_M:
                was = f"{float(depth) * 1e3:g} mm" if depth is not None else "no stated depth"
                return (
                    f"it was calibrated for holes of {was}, this one is "
                    f"{self.depth_m * 1e3:g} mm deep (thesis 6.2: the sleeve was moved)"
                )
        return None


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

    @property
    def calibrated(self) -> bool:
        """Whether it is itself a calibration (not nominal, nor composed of parts)."""
        return len(self.saved) == 1 and self.saved[0].name == self.name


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
        self._nominal: dict[str, Relation] = {}
        self._quiet = 0
        self._measured: dict[str, Relation] = {}

    @property
    def used(self) -> list[SavedPose]:
        return sorted(self._used.values(), key=lambda s: s.id)

    @property
    def nominal(self) -> list[Relation]:
        """The relations of `CALIBRATED_BY` the run used without a calibration of them."""
        return [self._nominal[name] for name in sorted(self._nominal)]

    @contextmanager
    def quiet(self) -> Iterator[None]:
        """Lookups that are only a calibration's start or its first guess: not recorded."""
        self._quiet += 1
        try:
            yield
        finally:
            self._quiet -= 1

    def measure_for_run(self, name: str, pose: Pose, source: str) -> None:
        """A relation measured in this run but not calibrated (eq. 6.19 at a docking without
        a chuck calibration): later tasks of the run use it, and it counts as nominal."""
        self._measured[name] = Relation(name, pose, source)

    def _calibration(self, name: str, need: Need | None = None) -> SavedPose | None:
        saved = self.store.latest_calibration(name)
        if saved is None or need is None or need.matches(saved) is None:
            return saved
        return None

    def _saved(self, name: str, saved: SavedPose) -> Relation:
        """A calibration the run relies on (the report lists it)."""
        if not self._quiet:
            self._used[saved.id] = saved
        return Relation(name, saved.pose, _calibration_source(saved), (saved,))

    def _uncalibrated(self, relation: Relation) -> Relation:
        """A relation of `CALIBRATED_BY` used without its calibration (the report lists it)."""
        if not self._quiet and relation.name in CALIBRATED_BY:
            self._nominal.setdefault(relation.name, relation)
        return relation

    def missing(self, need: Need) -> str | None:
        """Why the store holds no calibration for ``need`` (None when it does)."""
        saved = self.store.latest_calibration(need.name)
        if saved is None:
            return f"no calibration of it in {self.store.path}"
        why = need.matches(saved)
        return None if why is None else f"calibration #{saved.id} does not apply: {why}"

    def _nominal_pose(self, name: str) -> PoseModel | None:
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
            pose = offset.pose.to_pose()
            return self._uncalibrated(
                Relation(name, pose, f"nominal: task file line {offset.sourceline}")
            )
        nominal = self._nominal_pose(name)
        if nominal is not None:
            where = _NOMINAL_WHERE.get(name, "")
            source = f"nominal: cell {self.cell.id!r} {where}".rstrip()
            return self._uncalibrated(Relation(name, nominal.to_pose(), source))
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
        saved = self._calibration("T_flange_reflector", Need("T_flange_reflector", mount=mount))
        if saved is not None:
            return self._saved("T_flange_reflector", saved)
        return self._uncalibrated(
            _compose(
                "T_flange_reflector", self.get(f"T_flange_{mount}"), self.get("T_capto_reflector")
            )
        )

    def reflector_capto(self, mount: str) -> Relation:
        """T_reflector_capto of a male capto clamped in the chuck (thesis eq. 6.19's T^C2_ext).

        Calibrated by ``calibrate-chuck`` as ``T_c2_capto``; else measured at a docking of
        this run (eq. 6.19 against the module's probe); else the nominal chain
        T_flange_reflector⁻¹ · T_flange_chuck · T_chuck_capto.
        """
        _check_mount(mount)
        name = reflector_capto_name(mount)
        saved = self._calibration(name)
        if saved is not None:
            return self._saved(name, saved)
        if name in self._measured:
            return self._uncalibrated(self._measured[name])
        with self.quiet():  # the chain as a whole is the nominal relation
            flange_reflector = self.flange_reflector(mount)
        chain = _compose(
            name,
            flange_reflector,
            self.get("T_flange_chuck"),
            self.get("T_chuck_capto"),
            inverse_first=True,
        )
        return self._uncalibrated(Relation(name, chain.pose, f"nominal: {chain.source}"))

    def reflector_bushing(self, mount: str, depth_m: float | None = None) -> Relation:
        """T_reflector_bushing: calibrated by eq. 6.9 (for holes of ``depth_m``), else
        T_reflector_capto · T_capto_bushing."""
        _check_mount(mount)
        need = Need("T_reflector_bushing", mount=mount, depth_m=depth_m)
        saved = self._calibration("T_reflector_bushing", need)
        if saved is not None:
            return self._saved("T_reflector_bushing", saved)
        with self.quiet():
            chain = _compose(
                "T_reflector_bushing", self.reflector_capto(mount), self.get("T_capto_bushing")
            )
        why = self.missing(need) or ""
        return self._uncalibrated(
            Relation(chain.name, chain.pose, f"nominal ({why}): {chain.source}")
        )

    def capto_frame(self, frame_id: str, T_frame_capto: PoseModel | None) -> Relation | None:
        """T_capto_frame of a drill frame: calibrated by eq. 6.14, else the task file's
        ``<capto>`` (CAD's T_frame_capto, inverted), else the cell description's."""
        saved = self._calibration("T_capto_frame", Need("T_capto_frame", frame=frame_id))
        if saved is not None:
            return self._saved("T_capto_frame", saved)
        if T_frame_capto is not None:
            pose = T_frame_capto.to_pose().inv()
            return self._uncalibrated(
                Relation("T_capto_frame", pose, f"nominal: CAD <capto> of {frame_id}, inverted")
            )
        frame = self.cell.drill_frame
        if frame is not None and frame.id == frame_id and frame.frame is not None:
            source = f"nominal: cell {self.cell.id!r} [drill_frame] frame"
            return self._uncalibrated(Relation("T_capto_frame", frame.frame.to_pose(), source))
        return None

    def reflector_tcp(self, mount: str) -> Relation:
        """T_reflector_tcp of the spindle's cutter tip: calibrated, else
        T_reflector_capto · T_capto_tcp (the chuck's relation, eq. 6.19, and the cutter's)."""
        _check_mount(mount)
        saved = self._calibration("T_reflector_tcp", Need("T_reflector_tcp", mount=mount))
        if saved is not None:
            return self._saved("T_reflector_tcp", saved)
        return _compose("T_reflector_tcp", self.reflector_capto(mount), self.get("T_capto_tcp"))

    def chain(self, point: str, mount: str, depth_m: float | None = None) -> PointChain:
        """The frames of ``point`` with the reflector on ``mount`` (``depth_m``: the hole's,
        for the bushing)."""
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
            reflector_point = self.reflector_bushing(mount, depth_m)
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
