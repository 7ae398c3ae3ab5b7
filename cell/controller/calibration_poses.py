"""Robot poses for the co-optimisation of T_world_base and T_flange_reflector (thesis 6.1.1).

The fit needs pairs that turn the flange about at least two axes (the hand-eye equation
leaves the rotation about, and the translation along, a single screw axis free), and the
6DOF reflector works only within ±40° of the beam (thesis 2.1.2). So the poses of the
reflector's mount point spread their positions uniformly in a cube about the centre and
their tilts over every direction: the i-th pose turns the centre's orientation about the
i-th axis of a Fibonacci sphere, by 60-100 % of ``tilt``. A pose is kept only if the
robot reaches it within its joint limits (with a margin) and the reflector faces the
tracker within a safe angle; otherwise a new position and a smaller tilt are tried. The
poses are ordered by a nearest-neighbour tour, to keep the robot's travel short.
Everything is seeded: the same task gives the same poses.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose

MAX_INCIDENCE_RAD = math.radians(30.0)
"""Largest angle between the reflector's axis and the beam: 10° inside the ±40° cone."""

JOINT_MARGIN_RAD = math.radians(3.0)
"""Distance kept from every joint limit."""

TRIES_PER_POSE = 25

Inverse = Callable[[Pose], NDArray[np.float64]]
"""T_base_flange → axis angles, raising `ValueError` when out of reach (`SerialArm.inverse`)."""


class CalibrationPoseError(ValueError):
    """Not enough usable poses around the centre; the message says which limit bound."""


def fibonacci_directions(count: int) -> NDArray[np.float64]:
    """``count`` unit vectors spread evenly over the sphere (the golden-angle spiral)."""
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def incidence_rad(T_world_reflector: Pose) -> float:
    """Angle between the reflector's z axis and the direction to the tracker (world origin)."""
    p = T_world_reflector.position
    distance = float(np.linalg.norm(p))
    if distance == 0.0:
        return math.pi
    facing = -float(T_world_reflector.rotation_matrix[:, 2] @ p) / distance
    return math.acos(min(1.0, max(-1.0, facing)))


def calibration_poses(
    centre: Pose,
    count: int,
    *,
    spread_m: float,
    tilt_rad: float,
    seed: int,
    T_world_base: Pose,
    T_flange_mount: Pose,
    T_mount_reflector: Pose,
    inverse: Inverse,
    q_min: ArrayLike,
    q_max: ArrayLike,
    max_incidence_rad: float = MAX_INCIDENCE_RAD,
) -> list[Pose]:
    """``count`` world poses of the mount point around ``centre`` (see the module docstring).

    ``T_world_base``, ``T_flange_mount`` and ``T_mount_reflector`` are the nominal
    relations the reach and the reflector's angle are judged with.
    """
    if count < 3:
        raise ValueError(f"the co-optimisation needs at least 3 poses, got {count}")
    if not (spread_m > 0.0 and 0.0 < tilt_rad < math.pi / 2):
        raise ValueError(f"spread must be > 0 and tilt in (0, π/2), got {spread_m}, {tilt_rad}")
    rng = np.random.default_rng(seed)
    lower = np.asarray(q_min, dtype=float) + JOINT_MARGIN_RAD
    upper = np.asarray(q_max, dtype=float) - JOINT_MARGIN_RAD
    T_base_world, T_mount_flange = T_world_base.inv(), T_flange_mount.inv()
    axes = fibonacci_directions(count)[rng.permutation(count)]
    poses: list[Pose] = []
    rejected = {"reach": 0, "angle": 0}
    for axis in axes:
        for attempt in range(TRIES_PER_POSE):
            shrink = 0.85**attempt
            angle = tilt_rad * shrink * rng.uniform(0.6, 1.0)
            offset = rng.uniform(-spread_m, spread_m, 3) * shrink
            turn = Pose.from_rotvec(offset, axis * angle)
            candidate = Pose.from_matrix(_turned(turn, centre))
            if incidence_rad(candidate @ T_mount_reflector) > max_incidence_rad:
                rejected["angle"] += 1
                continue
            try:
                q = inverse(T_base_world @ candidate @ T_mount_flange)
            except ValueError:
                rejected["reach"] += 1
                continue
            if np.any(q < lower) or np.any(q > upper):
                rejected["reach"] += 1
                continue
            poses.append(candidate)
            break
        else:
            raise CalibrationPoseError(
                f"found only {len(poses)} of {count} calibration poses around the centre at "
                f"{np.round(centre.position, 3).tolist()} m: {rejected['reach']} candidates out "
                f"of reach or within {math.degrees(JOINT_MARGIN_RAD):g}° of a joint limit, "
                f"{rejected['angle']} with the reflector more than "
                f"{math.degrees(max_incidence_rad):g}° off the beam; move the centre, or "
                "reduce spread or tilt"
            )
    return _tour(poses)


def _turned(turn: Pose, centre: Pose) -> NDArray[np.float64]:
    """The centre turned about its own origin and moved, both in world axes."""
    m = np.eye(4)
    m[:3, :3] = turn.rotation_matrix @ centre.rotation_matrix
    m[:3, 3] = centre.position + turn.position
    return m


def _tour(poses: list[Pose]) -> list[Pose]:
    """A nearest-neighbour order from the first pose, by position."""
    remaining = list(range(1, len(poses)))
    order = [0]
    while remaining:
        here = poses[order[-1]].position
        nearest = min(remaining, key=lambda j: float(np.linalg.norm(poses[j].position - here)))
        remaining.remove(nearest)
        order.append(nearest)
    return [poses[i] for i in order]
