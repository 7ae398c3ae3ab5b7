"""A robot model from a URDF file, read through yourdfpy (an optional dependency: ``cell[urdf]``).

The serial chain from ``base_link`` to ``tip_link`` (default: the URDF's root and its
only leaf, or a link named ``flange`` or ``tool0``) must be six revolute joints and
fixed joints; `cell.robots.chain.arm_from_chain` turns it into a standard-DH `SerialArm`
and checks it against the chain's own kinematics. Joint values are the URDF's, which
for ROS-Industrial's KUKA and ABB support packages are the controller's axis angles.
A URDF cannot couple joints: for the IRB4400's parallel linkage give ``coupling`` (its
joints are then the model angles C·q) and the axis limits ``q_limits_rad``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.kinematics import DHLink, SerialArm
from cell.robots.chain import ChainError, ChainJoint, arm_from_chain

__all__ = ["arm_from_urdf", "chain_from_urdf"]


def _load(path: Path) -> Any:  # a yourdfpy.URDF; yourdfpy ships no types
    try:
        import yourdfpy
    except ImportError as exc:
        raise ChainError(
            f"{path}: reading a URDF needs yourdfpy: pip install 'cell[urdf]'"
        ) from exc
    try:
        return yourdfpy.URDF.load(
            str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
    except FileNotFoundError:
        raise ChainError(f"{path}: no such URDF file") from None
    except Exception as exc:  # yourdfpy raises assorted errors on malformed files
        raise ChainError(f"{path}: not a URDF yourdfpy can read: {exc}") from exc


def chain_from_urdf(
    path: str | Path, base_link: str | None = None, tip_link: str | None = None
) -> tuple[list[ChainJoint], NDArray[np.float64]]:
    """The revolute joints from ``base_link`` to ``tip_link`` and the fixed tip transform."""
    file = Path(path)
    robot = _load(file).robot
    by_child = {joint.child: joint for joint in robot.joints}
    children: dict[str, list[str]] = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint.child)
    links = [link.name for link in robot.links]
    root = base_link or next(name for name in links if name not in by_child)
    if tip_link is None:
        for candidate in ("flange", "tool0"):
            if candidate in links:
                tip_link = candidate
                break
        else:
            leaves = [name for name in links if name not in children]
            if len(leaves) != 1:
                raise ChainError(f"{file}: name the tip link: it has leaves {', '.join(leaves)}")
            tip_link = leaves[0]
    if tip_link not in links or root not in links:
        missing = tip_link if tip_link not in links else root
        raise ChainError(f"{file}: no link {missing!r} (links: {', '.join(links)})")
    path_joints = []
    link = tip_link
    while link != root:
        joint = by_child.get(link)
        if joint is None:
            raise ChainError(f"{file}: link {tip_link!r} does not descend from {root!r}")
        path_joints.append(joint)
        link = joint.parent
    path_joints.reverse()
    chain: list[ChainJoint] = []
    fixed = np.eye(4)
    for joint in path_joints:
        origin = np.asarray(joint.origin if joint.origin is not None else np.eye(4), dtype=float)
        if joint.type == "fixed":
            fixed = fixed @ origin
            continue
        if joint.type not in ("revolute", "continuous"):
            raise ChainError(f"{file}: joint {joint.name!r} is {joint.type}; only revolute joints")
        if joint.mimic is not None:
            raise ChainError(f"{file}: joint {joint.name!r} mimics another; give a coupling")
        limit = joint.limit
        lower = limit.lower if limit is not None and limit.lower is not None else -2 * np.pi
        upper = limit.upper if limit is not None and limit.upper is not None else 2 * np.pi
        axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        chain.append(ChainJoint(joint.name, fixed @ origin, axis, float(lower), float(upper)))
        fixed = np.eye(4)
    return chain, fixed


def arm_from_urdf(
    path: str | Path,
    base_link: str | None = None,
    tip_link: str | None = None,
    coupling: ArrayLike | None = None,
    q_limits_rad: Sequence[tuple[float, float]] | None = None,
    name: str | None = None,
) -> SerialArm:
    """The `SerialArm` of a URDF (see the module doc); raises `ChainError` naming the file."""
    file = Path(path)
    joints, tip = chain_from_urdf(file, base_link, tip_link)
    try:
        arm = arm_from_chain(joints, tip, name or file.stem)
    except ChainError as exc:
        raise ChainError(f"{file}: {exc}") from None
    if coupling is None and q_limits_rad is None:
        return arm
    C = np.eye(6) if coupling is None else np.asarray(coupling, dtype=float)
    limits = q_limits_rad or list(zip(arm.q_min.tolist(), arm.q_max.tolist(), strict=True))
    if len(limits) != 6:
        raise ChainError(f"{file}: q_limits_rad needs 6 (min, max) pairs, got {len(limits)}")
    links = [
        DHLink(link.alpha, link.a, link.d, link.offset, float(lo), float(hi))
        for link, (lo, hi) in zip(arm.links, limits, strict=True)
    ]
    return SerialArm(links, coupling=arm.coupling @ C, name=arm.name)
