"""The true cell: the relations the simulation draws around the nominal cell description.

The nominal relations (T_world_base, the mounts, the chuck's clamp, the reflector's adapter,
module and frame locations, the bushing) come from the cell description; the true ones are
drawn with ``[sim.errors]`` and the seed, or given in ``[sim.truth]``. Every simulated agent
resolves the same truth from the same description and seed, so none of them has to be told
where another's static bodies are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.celldesc import CellDescription, Spread
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.se3 import transform_from_rotvec
from devices.sim.seeding import rng_for

__all__ = [
    "ROBOT_MOUNTS",
    "CellTruth",
    "SimWorldError",
    "capto_clamping",
    "resolve_truth",
    "with_seed",
]

ROBOT_MOUNTS = ("c1", "c2", "chuck")


class SimWorldError(ValueError):
    """An operator action or a cell description the simulated world cannot carry out."""


@dataclass(frozen=True)
class CellTruth:
    """The true relations of the simulated cell (what calibration should find)."""

    T_world_base: Pose
    T_flange_mount: dict[str, Pose]  # c1, c2, chuck
    T_chuck_capto: Pose
    T_capto_reflector: Pose
    T_world_module_capto: dict[str, Pose]
    T_world_frame_capto: Pose | None
    T_capto_frame: Pose | None
    T_capto_bushing: Pose | None
    T_capto_tcp: Pose | None = None


def _perturbed(nominal: Pose, spread: Spread, rng: np.random.Generator) -> Pose:
    """``nominal`` moved by a seeded error: N(0, σ) per axis in translation and rotation."""
    error = Pose.from_rotvec(
        rng.normal(0.0, spread.position_m, 3), rng.normal(0.0, spread.rotation_rad, 3)
    )
    return nominal @ error


def _nominal(value: PoseModel | None, where: str, cell: CellDescription) -> Pose:
    if value is None:
        raise SimWorldError(
            f"cell {cell.id!r}: the simulation needs the nominal {where}; add it to the "
            "cell description (see cell/data/default_cell.toml)"
        )
    return value.to_pose()


def resolve_truth(cell: CellDescription) -> CellTruth:
    """The true cell: ``[sim.truth]`` where given, else nominal ⊕ a seeded ``[sim.errors]`` draw.

    Each relation draws from its own named stream of ``sim.seed``, so it does not change
    when another relation is added or overridden.
    """
    sim, errors, truth = cell.sim, cell.sim.errors, cell.sim.truth

    def true(name: str, given: PoseModel | None, nominal: Pose, spread: Spread) -> Pose:
        if given is not None:
            return given.to_pose()
        return _perturbed(nominal, spread, rng_for(sim.seed, "truth", name))

    base = true(
        "base",
        truth.base,
        _nominal(cell.robot.base, "robot.base (T_world_base)", cell),
        errors.base,
    )
    mounts = {}
    for mount in ROBOT_MOUNTS:
        nominal = _nominal(
            cell.robot.mounts.get(mount), f"robot.mounts.{mount} (T_flange_{mount})", cell
        )
        spread = errors.chuck if mount == "chuck" else errors.mounts
        mounts[mount] = true(f"mount/{mount}", truth.mounts.get(mount), nominal, spread)
    chuck_capto = true(
        "chuck_capto",
        truth.chuck_capto,
        _nominal(cell.robot.chuck_capto, "robot.chuck_capto (T_chuck_capto)", cell),
        errors.chuck_capto,
    )
    adapter = true(
        "reflector_adapter",
        truth.reflector_adapter,
        _nominal(
            cell.tracker.reflector_adapter, "tracker.reflector_adapter (T_capto_reflector)", cell
        ),
        errors.reflector_adapter,
    )
    modules = {
        m.id: true(
            f"module/{m.id}",
            truth.modules.get(m.id),
            _nominal(m.capto, f"capto of module {m.id} (T_world_capto)", cell),
            errors.modules,
        )
        for m in cell.modules
    }
    frame_capto = frame = bushing = None
    if cell.drill_frame is not None:
        f = cell.drill_frame
        frame_capto = true(
            "frame_capto",
            truth.frame_capto,
            _nominal(f.capto, f"capto of drill frame {f.id} (T_world_capto)", cell),
            errors.frame_capto,
        )
        frame = true(
            "frame",
            truth.frame,
            _nominal(f.frame, f"frame of drill frame {f.id} (T_capto_frame)", cell),
            errors.frame,
        )
    if cell.drill is not None:
        bushing = true(
            "bushing",
            truth.bushing,
            _nominal(cell.drill.bushing, "drill.bushing (T_capto_bushing)", cell),
            errors.bushing,
        )
    tcp = None
    if cell.spindle is not None:
        tcp = true(
            "tcp",
            truth.tcp,
            _nominal(cell.spindle.tcp, "spindle.tcp (T_capto_tcp)", cell),
            errors.tcp,
        )
    return CellTruth(base, mounts, chuck_capto, adapter, modules, frame_capto, frame, bushing, tcp)


def with_seed(cell: CellDescription, seed: int | None) -> CellDescription:
    """The cell description with ``sim.seed`` replaced (unchanged when ``seed`` is None)."""
    if seed is None or seed == cell.sim.seed:
        return cell
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimWorldError(f"seed must be a non-negative integer, got {seed!r}")
    return cell.model_copy(update={"sim": cell.sim.model_copy(update={"seed": seed})})


def capto_clamping(cell: CellDescription, rng: np.random.Generator) -> NDArray[np.float64]:
    """One Capto clamping's small random offset, 4×4 (``sim.errors.capto_repeatability``)."""
    s = cell.sim.errors.capto_repeatability
    return transform_from_rotvec(
        rng.normal(0.0, s.rotation_rad, 3), rng.normal(0.0, s.position_m, 3)
    )
