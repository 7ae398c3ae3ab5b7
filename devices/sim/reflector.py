"""The tracker's side of the simulated cell: where the reflector sits, and the line of sight.

The reflector travels on a Capto adapter (T_capto_reflector, the same on c1, c2, the chuck,
a module's or the drill frame's Capto); each mounting adds the Capto's small repeatability.
The adapter clamps on a Capto in one of `CAPTO_INDEXES` orientations about the Capto's axis,
the three positions of its tri-lobe polygon: index k turns it by k·120° about the capto's z
(T_capto_reflector(k) = Rz(k·120°)·T_capto_reflector). The default cell's adapter is an
elbow (the reflector looks along the capto's x), so at index 1 or 2 the reflector faces
120° away from where it faces at index 0: beyond the 6DOF reflector's ±40° acceptance
whenever index 0 faces the tracker.
Occluders (a person, a trolley) cut the beam from the tracker head, at the world origin, to
the reflector. The single-process `devices.sim.world.SimWorld` and the tracker agent share
these rules.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable

import numpy as np
from numpy.typing import NDArray

from cell.celldesc import CellDescription, OccluderSpec
from cell.se3 import matrix_from_rotvec
from devices.sim.truth import SimWorldError

CAPTO_INDEXES = 3
"""Orientations in which a Capto coupling clamps: its tri-lobe polygon repeats every 120°."""


def index_turn(index: int) -> NDArray[np.float64]:
    """Rz(index · 120°) as a 4×4: the adapter's turn about the capto axis at ``index``."""
    if not 0 <= index < CAPTO_INDEXES:
        raise SimWorldError(
            f"Capto index {index} does not exist: a Capto clamps in {CAPTO_INDEXES} "
            f"orientations, 0 to {CAPTO_INDEXES - 1}"
        )
    m = np.eye(4)
    m[:3, :3] = matrix_from_rotvec(np.array([0.0, 0.0, 2.0 * np.pi * index / CAPTO_INDEXES]))
    return m


__all__ = [
    "CAPTO_INDEXES",
    "LineOfSight",
    "ReflectorMount",
    "carrier_body",
    "index_turn",
    "mount_refusal",
    "segment_hits",
]


def segment_hits(occluder: OccluderSpec, end: NDArray[np.float64]) -> bool:
    """Whether the beam from the tracker (the world origin) to ``end`` meets the occluder."""
    centre = np.asarray(occluder.center_m, dtype=float)
    if occluder.radius_m is not None:
        f = min(max(float(centre @ end) / float(end @ end), 0.0), 1.0)
        return float(np.linalg.norm(centre - f * end)) <= occluder.radius_m
    half = np.asarray(occluder.half_extents_m, dtype=float)
    lo, hi = centre - half, centre + half
    t0, t1 = 0.0, 1.0
    for axis in range(3):
        if abs(end[axis]) < 1e-15:
            if not lo[axis] <= 0.0 <= hi[axis]:
                return False
            continue
        a, b = lo[axis] / end[axis], hi[axis] / end[axis]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


class LineOfSight:
    """The occluders standing in the cell, and whether they leave the beam clear."""

    def __init__(self, occluders: Iterable[OccluderSpec] = ()) -> None:
        self._occluders: dict[str, OccluderSpec] = {o.id: o for o in occluders}

    def add(self, occluder: OccluderSpec) -> None:
        self._occluders[occluder.id] = occluder

    def remove(self, occluder_id: str) -> None:
        if self._occluders.pop(occluder_id, None) is None:
            raise SimWorldError(
                f"no occluder {occluder_id!r}; occluders: {', '.join(self._occluders) or 'none'}"
            )

    def clear(self, p_world: NDArray[np.float64]) -> bool:
        """Whether the beam from the tracker to ``p_world`` passes every occluder."""
        return not any(segment_hits(o, p_world) for o in self._occluders.values())


class ReflectorMount:
    """One reflector: the body it sits on and its adapter as this mounting placed it."""

    def __init__(self, T_capto_reflector: NDArray[np.float64]) -> None:
        self._T_capto_reflector = T_capto_reflector
        self.on: str | None = None
        self.index = 0
        self.T_body_reflector = np.eye(4)  # the adapter, with this mounting's repeatability

    def mount(self, body: str | None, repeatability: NDArray[np.float64], index: int = 0) -> None:
        """Put the adapter on ``body`` in Capto orientation ``index`` (see `index_turn`)."""
        turn = index_turn(index)
        self.on, self.index = body, index
        self.T_body_reflector = turn @ self._T_capto_reflector @ repeatability


def carrier_body(place: str, cell: CellDescription) -> str:
    """The bus body (``sim/body/<name>``) whose pose carries a reflector on ``place``.

    c1 and c2 are the robot's mounts; ``chuck`` is the male Capto seat in the chuck
    (``chuck.capto``); a module or the drill frame is its Capto (``<id>.capto``).
    """
    if place in ("c1", "c2"):
        return place
    if place == "chuck":
        return "chuck.capto"
    if place in cell.reflector_mounts:
        return f"{place}.capto"
    raise SimWorldError(
        f"cannot mount the reflector on {place!r}; places: {', '.join(cell.reflector_mounts)}"
    )


def mount_refusal(
    place: str | None,
    cell: CellDescription,
    chuck_holds: str | None,
    chuck_closed: bool,
    docked: Collection[str] = (),
) -> str | None:
    """Why the operator cannot put a reflector on ``place`` now, or None if they can."""
    if place is None:
        return None
    known = cell.reflector_mounts
    if place not in known:
        return f"cannot mount the reflector on {place!r}; places: {', '.join(known)}"
    if place in docked:
        return f"cannot mount the reflector on {place}: the robot's chuck is docked on its Capto"
    if place == "chuck" and (chuck_holds is not None or not chuck_closed):
        return (
            "cannot mount the reflector in the chuck: it holds "
            f"{chuck_holds or 'nothing and is open'}; it must be closed and empty"
        )
    return None
