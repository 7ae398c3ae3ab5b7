"""A chain of revolute joints turned into a standard-DH `SerialArm`, and a DH arm into URDF.

A URDF (or a robot's data sheet) gives each joint as a fixed transform from its parent
and an axis. `arm_from_chain` finds, from the joint axes at the zero position, the
standard Denavit-Hartenberg table of the same arm (common normals between successive
axes; Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, 3.2-3.4), with
each joint's sense folded into a ±1 coupling, so that ``q`` stays the controller's axis
angle. Of the DH tables that fit, it prefers one shaped like the IRB4400 (α = −90°, 0,
−90°, 90°, −90°, 0), for which `SerialArm` has its analytic inverse. It checks its
result against the chain's own forward kinematics and refuses an arm DH cannot express
(axis 1 off the base's z axis, a flange that no last DH link reaches).

`urdf_from_arm` writes a `SerialArm` as URDF: one revolute joint per DH link about the
link's z axis, its fixed part as the next joint's origin. A URDF has no coupled joints:
its joint values are the model angles θ − offset, i.e. C·q.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.kinematics import DHLink, SerialArm

__all__ = ["ChainError", "ChainJoint", "arm_from_chain", "chain_forward", "urdf_from_arm"]


class ChainError(ValueError):
    """A joint chain that a six-axis standard-DH arm cannot express; the message says why."""


@dataclass(frozen=True)
class ChainJoint:
    """A revolute joint: its frame in its parent's (4×4, m) at q = 0, its axis in that frame,
    its limits (rad). ``q`` turns the child by q about ``axis`` (URDF joint semantics)."""

    name: str
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]
    lower: float
    upper: float


def _rot(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def chain_forward(
    joints: Sequence[ChainJoint],
    T_last_tip: NDArray[np.float64],
    q: Sequence[float] | NDArray[np.float64],
) -> NDArray[np.float64]:
    """T_base_tip of the chain at joint values ``q`` (its own forward kinematics)."""
    T = np.eye(4)
    for joint, value in zip(joints, q, strict=True):
        T = T @ joint.origin
        R = np.eye(4)
        R[:3, :3] = _rot(joint.axis, float(value))
        T = T @ R
    return T @ T_last_tip


def _dh(T: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """(θ, d, a, α) of a transform that is Rz(θ)·Tz(d)·Tx(a)·Rx(α); raises if it is not."""
    R, p = T[:3, :3], T[:3, 3]
    # Rz(θ)Rx(α) has R[2,0] = 0; p = (a cos θ, a sin θ, d)
    if abs(R[2, 0]) > 1e-7:
        raise ChainError("not a DH link (the link's x axis is not normal to the joint axis)")
    theta = math.atan2(R[1, 0], R[0, 0])
    alpha = math.atan2(R[2, 1], R[2, 2])
    a = p[0] * math.cos(theta) + p[1] * math.sin(theta)
    if abs(-p[0] * math.sin(theta) + p[1] * math.cos(theta)) > 1e-7:
        raise ChainError("not a DH link (an offset along the link's y axis)")
    return theta, float(p[2]), float(a), alpha


def _frames(
    points: list[NDArray[np.float64]],
    axes: list[NDArray[np.float64]],
    T_tip: NDArray[np.float64],
    alpha_signs: Sequence[float],
) -> list[NDArray[np.float64]]:
    """DH frames 0..6 (world, at q = 0) for joint axes (point, z direction)."""
    frames = [np.eye(4)]
    x_prev = np.array([1.0, 0.0, 0.0])
    o_prev = np.zeros(3)
    for i in range(1, 6):
        z0, z1 = axes[i - 1], axes[i]
        p0, p1 = points[i - 1], points[i]
        n = np.cross(z0, z1)
        if np.linalg.norm(n) < 1e-9:  # parallel axes: the normal through o_prev
            w = p1 - o_prev
            w_perp = w - (w @ z0) * z0
            coincident = np.linalg.norm(w_perp) < 1e-9
            x = x_prev if coincident else w_perp / np.linalg.norm(w_perp)
            origin = p1 + ((o_prev - p1) @ z1) * z1  # the foot on axis i+1
        else:
            x = n / np.linalg.norm(n) * alpha_signs[i - 1]
            # closest points between the lines p0 + t z0 and p1 + u z1
            w0 = p0 - p1
            b = z0 @ z1
            d, e = z0 @ w0, z1 @ w0
            denominator = 1.0 - b * b
            u = (e - b * d) / denominator
            origin = p1 + u * z1
        y = np.cross(z1, x)
        F = np.eye(4)
        F[:3, 0], F[:3, 1], F[:3, 2], F[:3, 3] = x, y, z1, origin
        frames.append(F)
        x_prev, o_prev = x, origin
    frames.append(T_tip)
    return frames


def arm_from_chain(
    joints: Sequence[ChainJoint], T_last_tip: NDArray[np.float64], name: str = "arm"
) -> SerialArm:
    """The standard-DH `SerialArm` of a six-joint revolute chain; raises `ChainError`."""
    if len(joints) != 6:
        raise ChainError(f"{name}: a six-axis arm needs 6 revolute joints, got {len(joints)}")
    # The joint axes (point, direction) in the base frame at q = 0, and the tip.
    points, directions = [], []
    T = np.eye(4)
    for joint in joints:
        T = T @ joint.origin
        axis = np.asarray(joint.axis, dtype=float)
        if np.linalg.norm(axis) < 1e-12:
            raise ChainError(f"{name}: joint {joint.name!r} has a zero axis")
        points.append(T[:3, 3].copy())
        directions.append(T[:3, :3] @ (axis / np.linalg.norm(axis)))
    T_tip = T @ T_last_tip
    if abs(abs(directions[0][2]) - 1.0) > 1e-9 or np.linalg.norm(points[0][:2]) > 1e-9:
        raise ChainError(
            f"{name}: axis 1 must lie on the base's z axis for a DH model without a base "
            "transform (move the base frame onto it)"
        )
    last = joints[-1]
    z_tip = T_tip[:3, 2]
    if abs(abs(z_tip @ directions[5]) - 1.0) > 1e-9:
        raise ChainError(
            f"{name}: the tip's z axis must lie along joint {last.name!r}'s axis "
            "(give the flange frame with z out of the flange)"
        )
    candidates: list[SerialArm] = []
    # Each joint's sense: the DH z axis is ±its axis; the base's z and the tip's z fix the ends.
    s1 = 1.0 if directions[0][2] > 0 else -1.0
    s6 = 1.0 if z_tip @ directions[5] > 0 else -1.0
    for middle in itertools.product((1.0, -1.0), repeat=4):
        signs = (s1, *middle, s6)
        axes = [s * d for s, d in zip(signs, directions, strict=True)]
        for alpha_signs in itertools.product((1.0, -1.0), repeat=5):
            try:
                arm = _arm(joints, points, axes, T_tip, signs, alpha_signs, name)
            except ChainError:
                continue
            if _matches(arm, joints, T_last_tip):
                if arm._family:
                    return arm
                candidates.append(arm)
    if candidates:
        return candidates[0]
    raise ChainError(f"{name}: no standard-DH table reproduces the chain's kinematics")


def _arm(
    joints: Sequence[ChainJoint],
    points: list[NDArray[np.float64]],
    axes: list[NDArray[np.float64]],
    T_tip: NDArray[np.float64],
    signs: Sequence[float],
    alpha_signs: Sequence[float],
    name: str,
) -> SerialArm:
    frames = _frames(points, axes, T_tip, alpha_signs)
    links = []
    for i in range(6):
        theta, d, a, alpha = _dh(np.linalg.inv(frames[i]) @ frames[i + 1])
        lo, hi = joints[i].lower, joints[i].upper
        links.append(DHLink(alpha=alpha, a=a, d=d, offset=theta, q_min=lo, q_max=hi))
    return SerialArm(links, coupling=np.diag(signs), name=name)


def _matches(arm: SerialArm, joints: Sequence[ChainJoint], T_last_tip: NDArray[np.float64]) -> bool:
    rng = np.random.default_rng(0)
    for _ in range(8):
        q = rng.uniform(-math.pi, math.pi, 6)
        if not np.allclose(arm.forward_matrix(q), chain_forward(joints, T_last_tip, q), atol=1e-9):
            return False
    return True


def urdf_from_arm(arm: SerialArm, name: str | None = None) -> str:
    """The arm as URDF text: links base_link, link_1..link_6, flange (see the module doc)."""
    robot = name or arm.name
    parts = [f'<?xml version="1.0"?>\n<robot name="{robot}">', '  <link name="base_link"/>']
    previous = "base_link"
    origin = "0 0 0", "0 0 0"
    for i, link in enumerate(arm.links, start=1):
        child = f"link_{i}"
        parts.append(f'  <link name="{child}"/>')
        theta_min, theta_max = _model_limits(arm, i - 1)
        parts.append(
            f'  <joint name="joint_{i}" type="revolute">\n'
            f'    <parent link="{previous}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{origin[0]}" rpy="{origin[1]}"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{theta_min!r}" upper="{theta_max!r}" effort="0" velocity="1"/>\n'
            "  </joint>"
        )
        # the link's fixed part Rz(offset)·Tz(d)·Tx(a)·Rx(α): xyz then rpy = (α, 0, offset)
        c, s = math.cos(link.offset), math.sin(link.offset)
        origin = (
            f"{link.a * c!r} {link.a * s!r} {link.d!r}",
            f"{link.alpha!r} 0 {link.offset!r}",
        )
        previous = child
    parts.append('  <link name="flange"/>')
    parts.append(
        '  <joint name="joint_flange" type="fixed">\n'
        f'    <parent link="{previous}"/>\n    <child link="flange"/>\n'
        f'    <origin xyz="{origin[0]}" rpy="{origin[1]}"/>\n  </joint>'
    )
    parts.append("</robot>\n")
    return "\n".join(parts)


def _model_limits(arm: SerialArm, i: int) -> tuple[float, float]:
    """Limits of the model angle C·q on axis i where C's row i is one ±1 entry, else ±2π."""
    row = arm.coupling[i]
    if np.count_nonzero(row) == 1:
        j = int(np.flatnonzero(row)[0])
        ends = sorted((row[j] * arm.q_min[j], row[j] * arm.q_max[j]))
        return float(ends[0]), float(ends[1])
    return -2 * math.pi, 2 * math.pi
