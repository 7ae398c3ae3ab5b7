"""Serial-arm kinematics: the ABB IRB4400 as a standard Denavit-Hartenberg chain.

Source: Sunnanbo 2003 (seed 003) appendix B, the Robotics Toolbox model
``link([alpha A theta D sigma offset], 'standard')`` verified against the S4
controller to 1e-3°. Each link is A_i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i) with
θ_i = model joint angle + offset_i.

Joint angles ``q`` everywhere in the product are the ABB controller's axis
angles, and the joint limits apply to them. The IRB4400's parallel linkage
makes "the real link 3 angle the sum of the link 2 and link 3 angles in the
model" (appendix B), so the model's third angle is q3 − q2. A coupling matrix
C maps them: θ = C·q + offset.

Joint limits. Only the per-axis limits of appendix B are enforced. In the ABB
angles the box q2 ∈ [−70°, 95°], q3 ∈ [−60°, 60°] keeps the angle between
the lower and the upper arm within about 45°-150°, so the linkage never comes
near its collapsed (0°) or stretched (180°) states; the source gives no
coupled q2/q3 limit, and none is added.

Configurations follow ABB's ``confdata`` ``cfx`` (RAPID reference):
shoulder front/back is the wrist centre in front of / behind axis 1, elbow
up/down the wrist centre in front of / behind the lower arm, wrist noflip/flip
axis 5 positive / negative; ``cfx = 4·back + 2·down + flip``. ABB's cf1, cf4
and cf6 (the quadrants of axes 1, 4 and 6) are chosen through ``near``:
`confdata_hint` turns a whole confdata into a configuration and a hint.

The inverse is analytic for the nominal arm (spherical wrist, joint 2 and 3
axes parallel). For a perturbed arm (the simulated truth, an identified model)
the analytic solution of its nominal-shaped part is the seed of a few damped
Gauss-Newton steps on the full model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose

__all__ = [
    "Configuration",
    "DHLink",
    "JointLimitError",
    "KinematicsError",
    "SerialArm",
    "UnreachableError",
    "confdata_hint",
    "irb4400",
]

LIMIT_TOLERANCE_RAD = 1e-9
"""Numerical slack on joint limits, so that a solution exactly on a limit is accepted."""

IK_POSITION_TOLERANCE_M = 1e-10
IK_ROTATION_TOLERANCE_RAD = 1e-10
_IK_MAX_ITERATIONS = 12
_IK_DAMPING = 1e-10  # Levenberg term on JᵀJ, only to survive an exactly singular step
_SINGULAR_SIN_Q5 = 1e-9  # |sin q5| below which axes 4 and 6 are aligned (wrist singularity)
_FAMILY_TOLERANCE = 0.05  # rad on α, m on the nominally-zero lengths: still IRB4400-shaped
# Seeds for perturbed arms, which the analytic solution only approximates:
_SEED_REACH_SLACK = 0.01  # on cos(θ3 + φ'): about 4 mm beyond the nominal-shaped reach
_ZERO6 = np.zeros(6)
_WRIST_TURNS = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 1.0])  # axes whose turn follows ``near``
_TWO_PI = 2.0 * math.pi
_SEED_SINGULAR = 0.01  # |sin q5| below which the seed keeps q4 from ``near``
_SEED_SINGULAR_M = 0.01  # distance from axis 1 (m) below which the seed keeps q1 from ``near``
_SEED_ELBOW_MARGINS = (0.0, 0.02, 0.1)  # rad from the stretched arm, tried in turn


class KinematicsError(ValueError):
    """A pose or joint vector the arm cannot take."""


class UnreachableError(KinematicsError):
    """The target is outside the arm's reach, or the solver could not reach it.

    ``wrist_distance_m`` and ``reach_m`` (m), when known: how far the wrist centre would be
    from axis 2, and the range of distances the arm reaches, for a caller to word in its
    own units.
    """

    def __init__(
        self,
        message: str,
        *,
        wrist_distance_m: float | None = None,
        reach_m: tuple[float, float] | None = None,
    ) -> None:
        super().__init__(message)
        self.wrist_distance_m = wrist_distance_m
        self.reach_m = reach_m


class JointLimitError(KinematicsError):
    """Every solution for the target puts some axis beyond its limit; the message names it.

    ``axis`` (1-6), ``value_rad``, ``limit_rad`` and ``range_rad``, when known: the axis
    nearest to being valid, where it would be, the limit it passes and the axis's range.
    """

    def __init__(
        self,
        message: str,
        *,
        axis: int | None = None,
        value_rad: float | None = None,
        limit_rad: float | None = None,
        range_rad: tuple[float, float] | None = None,
    ) -> None:
        super().__init__(message)
        self.axis = axis
        self.value_rad = value_rad
        self.limit_rad = limit_rad
        self.range_rad = range_rad


@dataclass(frozen=True)
class DHLink:
    """One standard-DH link: α and offset in rad, a and d in m, limits of the ABB axis in rad."""

    alpha: float
    a: float
    d: float
    offset: float
    q_min: float
    q_max: float

    def __post_init__(self) -> None:
        values = (self.alpha, self.a, self.d, self.offset, self.q_min, self.q_max)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"DH link parameters must be finite, got {self}")
        if self.q_min >= self.q_max:
            raise ValueError(f"joint limits must have q_min < q_max, got {self}")


@dataclass(frozen=True)
class Configuration:
    """Which of the up to eight arm solutions: ABB ``confdata`` ``cfx`` (see the module doc)."""

    shoulder: Literal["front", "back"] = "front"
    elbow: Literal["up", "down"] = "up"
    wrist: Literal["noflip", "flip"] = "noflip"

    def __post_init__(self) -> None:
        if self.shoulder not in ("front", "back"):
            raise ValueError(f"shoulder must be 'front' or 'back', got {self.shoulder!r}")
        if self.elbow not in ("up", "down"):
            raise ValueError(f"elbow must be 'up' or 'down', got {self.elbow!r}")
        if self.wrist not in ("noflip", "flip"):
            raise ValueError(f"wrist must be 'noflip' or 'flip', got {self.wrist!r}")

    @property
    def cfx(self) -> int:
        """ABB ``cfx``: 4·(shoulder back) + 2·(elbow down) + (wrist flip), 0..7."""
        return 4 * (self.shoulder == "back") + 2 * (self.elbow == "down") + (self.wrist == "flip")

    @classmethod
    def from_cfx(cls, cfx: int) -> Configuration:
        if not isinstance(cfx, int) or not 0 <= cfx <= 7:
            raise ValueError(f"ABB cfx must be an integer 0..7, got {cfx!r}")
        return cls(
            shoulder="back" if cfx & 4 else "front",
            elbow="down" if cfx & 2 else "up",
            wrist="flip" if cfx & 1 else "noflip",
        )

    @classmethod
    def all(cls) -> tuple[Configuration, ...]:
        return tuple(cls.from_cfx(c) for c in range(8))

    def __str__(self) -> str:
        return f"{self.shoulder}/{self.elbow}/{self.wrist} (cfx {self.cfx})"


def _deg(value: float) -> str:
    return f"{math.degrees(value):.3f}°"


def _rotation_error(R_target: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector of R_target·Rᵀ (base frame), exact for any angle below π."""
    E = R_target @ R.T
    w = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    s = 0.5 * float(np.linalg.norm(w))
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    angle = math.atan2(s, c)
    if s < 1e-12:
        return 0.5 * w  # small angle: sin θ ≈ θ
    return w * (angle / (2.0 * s))


class SerialArm:
    """A six-axis arm: standard DH links, a joint coupling and the ABB axis limits.

    ``forward`` / ``forward_matrix`` give T_base_flange; ``frames`` gives every
    link frame, which the simulation needs for gravity torques. All joint vectors
    are ABB axis angles in rad. Instances are immutable.
    """

    def __init__(
        self,
        links: Sequence[DHLink],
        coupling: ArrayLike | None = None,
        name: str = "arm",
    ) -> None:
        if len(links) != 6:
            raise ValueError(f"{name}: a SerialArm needs 6 links, got {len(links)}")
        self.links: tuple[DHLink, ...] = tuple(links)
        self.name = name
        C = np.eye(6) if coupling is None else np.asarray(coupling, dtype=float)
        if C.shape != (6, 6) or not np.all(np.isfinite(C)):
            raise ValueError(f"{name}: coupling must be a finite 6×6 matrix, got shape {C.shape}")
        if abs(np.linalg.det(C)) < 1e-9:
            raise ValueError(f"{name}: coupling matrix is singular")
        self.coupling = C
        self.coupling.flags.writeable = False
        self._coupling_inv = np.linalg.inv(C)
        self.q_min = np.array([link.q_min for link in self.links])
        self.q_max = np.array([link.q_max for link in self.links])
        self._alpha = np.array([link.alpha for link in self.links])
        self._a = np.array([link.a for link in self.links])
        self._d = np.array([link.d for link in self.links])
        self._offset = np.array([link.offset for link in self.links])
        self._ca, self._sa = np.cos(self._alpha), np.sin(self._alpha)
        # Plain floats for the scalar code of the analytic inverse (numpy scalars are slower).
        self._alpha_cs = [(float(c), float(s)) for c, s in zip(self._ca, self._sa, strict=True)]
        self._offset_list = self._offset.tolist()
        a, d = self._a.tolist(), self._d.tolist()
        self._seed_geometry = (
            a[0], d[0], a[1], d[5],
            d[1] + d[2],  # d2 + d3 (zero on the nominal arm) shift the wrist sideways along z1
            math.hypot(a[2], d[3]),  # L3
            math.atan2(d[3], a[2]),  # φ'
        )  # fmt: skip
        # Rows 0 and 1 of A_i are cos θ·P + sin θ·Q and sin θ·P − cos θ·Q; rows 2, 3 are fixed.
        self._P = np.stack([np.ones(6), np.zeros(6), np.zeros(6), self._a], axis=1)
        self._Q = np.stack([np.zeros(6), -self._ca, self._sa, np.zeros(6)], axis=1)
        self._template = np.zeros((6, 4, 4))
        self._template[:, 2, 1] = self._sa
        self._template[:, 2, 2] = self._ca
        self._template[:, 2, 3] = self._d
        self._template[:, 3, 3] = 1.0
        self.q_min.flags.writeable = False
        self.q_max.flags.writeable = False
        self._q_min_tol = self.q_min - LIMIT_TOLERANCE_RAD
        self._q_max_tol = self.q_max + LIMIT_TOLERANCE_RAD
        self._family = self._is_irb4400_family()
        self._exact_analytic = self._family and self._shape_deviation() == (0.0, 0.0)
        # The zero position is elbow up by definition: fix the sign of the elbow test.
        self._elbow_sign = 1.0
        if self.configuration(np.zeros(6)).elbow == "down":
            self._elbow_sign = -1.0

    # -- structure ----------------------------------------------------------------------
    def _shape_deviation(self) -> tuple[float, float]:
        """How far the arm is from the IRB4400's shape: max |α − α_nominal| and the largest
        of the lengths that are zero on the nominal arm (d2, d3, a4, a5, d5, a6)."""
        alpha_nominal = np.array([-0.5, 0.0, -0.5, 0.5, -0.5, 0.0]) * math.pi
        zero_lengths = [self._d[1], self._d[2], self._a[3], self._a[4], self._d[4], self._a[5]]
        return float(np.max(np.abs(self._alpha - alpha_nominal))), max(abs(v) for v in zero_lengths)

    def _is_irb4400_family(self) -> bool:
        alpha, length = self._shape_deviation()
        # Each axis may turn either way (KUKA's A1, A4, A6): C = S·C0, S diagonal ±1.
        S = np.diag(np.where(np.diag(self.coupling) < 0.0, -1.0, 1.0))
        C0 = S @ self.coupling
        coupled = np.allclose(C0, _irb4400_coupling()) or np.allclose(C0, np.eye(6))
        return alpha < _FAMILY_TOLERANCE and length < _FAMILY_TOLERANCE and bool(coupled)

    # -- forward ------------------------------------------------------------------------
    def _link_matrices(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """A_i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i), shape (6, 4, 4)."""
        theta = self.coupling @ q + self._offset
        ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
        A = self._template.copy()
        A[:, 0] = ct * self._P + st * self._Q
        A[:, 1] = st * self._P - ct * self._Q
        return A

    def forward_matrix(self, joints_rad: ArrayLike) -> NDArray[np.float64]:
        """T_base_flange as a 4×4 array: the fast path for hot loops (no validation)."""
        A = self._link_matrices(np.asarray(joints_rad, dtype=float))
        return A[0] @ A[1] @ A[2] @ A[3] @ A[4] @ A[5]

    def forward(self, joints_rad: ArrayLike) -> Pose:
        """T_base_flange for ABB axis angles in rad (limits are not checked)."""
        return Pose.from_matrix_unchecked(self.forward_matrix(_joints(joints_rad)))

    def frames(self, joints_rad: ArrayLike) -> NDArray[np.float64]:
        """T_base_link_i for i = 0..6, shape (7, 4, 4); index 0 is the base, 6 the flange."""
        A = self._link_matrices(np.asarray(joints_rad, dtype=float))
        T = np.empty((7, 4, 4))
        T[0] = np.eye(4)
        for i in range(6):
            T[i + 1] = T[i] @ A[i]
        return T

    def jacobian(self, joints_rad: ArrayLike) -> NDArray[np.float64]:
        """Geometric Jacobian (6, 6) in the base frame, w.r.t. the ABB axis angles.

        Rows are (linear velocity of the flange origin, angular velocity), both in
        base coordinates; columns are q̇1..q̇6. Model column i is
        [z_{i−1} × (p − o_{i−1}); z_{i−1}], and the coupling maps it: J_q = J_θ·C.
        """
        return self.jacobian_from_frames(self.frames(_joints(joints_rad)))

    def jacobian_from_frames(self, T: NDArray[np.float64]) -> NDArray[np.float64]:
        """`jacobian` from link frames already computed with `frames` (hot loops)."""
        z = T[:6, :3, 2]
        o = T[:6, :3, 3]
        p = T[6, :3, 3]
        J = np.empty((6, 6))
        J[:3] = _cross_rows(z, p - o).T
        J[3:] = z.T
        return J @ self.coupling

    # -- limits -------------------------------------------------------------------------
    def limit_violation(self, joints_rad: ArrayLike) -> tuple[int, float, float] | None:
        """(axis index, value, violated limit) of the worst violation, or None."""
        q = _joints(joints_rad)
        below = self.q_min - LIMIT_TOLERANCE_RAD - q
        above = q - self.q_max - LIMIT_TOLERANCE_RAD
        excess = np.maximum(below, above)
        i = int(np.argmax(excess))
        if excess[i] <= 0.0:
            return None
        return i, float(q[i]), float(self.q_min[i] if below[i] > above[i] else self.q_max[i])

    def within_limits(self, joints_rad: NDArray[np.float64]) -> bool:
        """Fast check for hot loops (no validation); `check_limits` says which axis failed."""
        # Both factors are ≥ 0 exactly when the axis is inside its (tolerant) range.
        inside = (joints_rad - self._q_min_tol) * (self._q_max_tol - joints_rad)
        return bool(inside.min() >= 0.0)

    def check_limits(self, joints_rad: ArrayLike) -> None:
        """Raise `JointLimitError` naming the axis, its value and the limit in degrees."""
        violation = self.limit_violation(joints_rad)
        if violation is not None:
            raise self._limit_error(self._limit_message(*violation), *violation)

    def _limit_error(self, message: str, i: int, value: float, limit: float) -> JointLimitError:
        return JointLimitError(
            message,
            axis=i + 1,
            value_rad=float(value),
            limit_rad=float(limit),
            range_rad=(float(self.q_min[i]), float(self.q_max[i])),
        )

    def _limit_message(self, i: int, value: float, limit: float) -> str:
        lo, hi = _deg(self.q_min[i]), _deg(self.q_max[i])
        side = "above its upper" if limit == self.q_max[i] else "below its lower"
        return (
            f"{self.name}: axis {i + 1} would be at {_deg(value)}, {side} limit {_deg(limit)} "
            f"(range [{lo}, {hi}])"
        )

    # -- configuration ------------------------------------------------------------------
    def configuration(self, joints_rad: ArrayLike) -> Configuration:
        """The ABB configuration (cfx) of a joint vector; see the module docstring."""
        q = _joints(joints_rad)
        T = self.frames(q)
        # Shoulder: the wrist centre's coordinate along frame 1's radial axis x1.
        radial = float(T[1, :3, 0] @ T[4, :3, 3])
        # Elbow: the side of the stretched-arm fold the wrist centre is on, i.e. the
        # sign of det ∂w/∂(θ1, θ2, θ3) with the shoulder's sign taken out. On the
        # nominal arm it is the sign of sin(θ3 + φ'), positive with the wrist
        # centre in front of the lower arm ("up").
        w = T[4, :3, 3]
        J_w = _cross_rows(T[:3, :3, 2], w - T[:3, :3, 3])
        up = float(np.linalg.det(J_w)) * radial * self._elbow_sign >= 0.0
        return Configuration(
            shoulder="front" if radial >= 0.0 else "back",
            elbow="up" if up else "down",
            wrist="noflip" if q[4] >= 0.0 else "flip",
        )

    def confdata(self, joints_rad: ArrayLike) -> tuple[int, int, int, int]:
        """ABB ``confdata`` (cf1, cf4, cf6, cfx): the quadrants ⌊q/90°⌋ of axes 1, 4, 6 and cfx."""
        q = _joints(joints_rad)
        cf1, cf4, cf6 = (math.floor(q[i] / (math.pi / 2) + 1e-12) for i in (0, 3, 5))
        return cf1, cf4, cf6, self.configuration(q).cfx

    # -- inverse ------------------------------------------------------------------------
    def inverse(
        self,
        T_base_flange: Pose,
        config: Configuration | None = None,
        near: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """ABB axis angles (rad) that put the flange at ``T_base_flange``.

        All solutions within the limits are found (up to 8 configurations, and
        the 2π turns of axes 4 and 6 that the limits admit). ``config`` keeps
        only that configuration; ``near`` picks the solution closest to a joint
        vector (Euclidean in rad), otherwise the one closest to the zero position.
        Raises `UnreachableError` when no solution exists and `JointLimitError`
        when every solution violates a limit (naming the axis nearest to being valid).
        """
        if not isinstance(T_base_flange, Pose):
            raise TypeError(f"T_base_flange must be a Pose, got {type(T_base_flange).__name__}")
        reference = np.zeros(6) if near is None else _joints(near, "near")
        solutions = self.inverse_all(T_base_flange, config, near=near)
        if not solutions:
            configs = "any configuration" if config is None else f"configuration {config}"
            distance, lo, hi = self._wrist_reach(T_base_flange.matrix)
            raise UnreachableError(
                f"{self.name}: flange pose {T_base_flange} is out of reach in {configs}: its "
                f"wrist centre is {distance:.3f} m from axis 2 (reach {lo:.3f}-{hi:.3f} m)",
                wrist_distance_m=distance,
                reach_m=(lo, hi),
            )
        valid = [c for q in solutions for c in self._turns(q) if self.within_limits(c)]
        if not valid:
            # Name the violation of the solution that comes closest to being valid.
            violations = [v for q in solutions if (v := self.limit_violation(q)) is not None]
            _, worst = min(
                (abs(value - limit), (i, value, limit)) for i, value, limit in violations
            )
            where = "" if config is None else f" in configuration {config}"
            raise self._limit_error(
                f"{self._limit_message(*worst)}{where}: no solution for flange "
                f"pose {T_base_flange} is within the joint limits",
                *worst,
            )
        distances = [float(np.sum((c - reference) ** 2)) for c in valid]
        return valid[int(np.argmin(distances))]

    def inverse_all(
        self,
        T_base_flange: Pose,
        config: Configuration | None = None,
        near: ArrayLike | None = None,
    ) -> list[NDArray[np.float64]]:
        """Every exact solution, one per configuration, limits not applied.

        Axes 4 and 6 take the turn closest to ``near`` (else to 0); ``near`` also
        picks axis 4 on the wrist singularity, where only q4 + q6 is defined.
        """
        reference = None if near is None else _joints(near, "near")
        if not self._family:
            raise KinematicsError(
                f"{self.name}: inverse() supports arms shaped like the IRB4400 "
                "(α = −90°, 0, −90°, 90°, −90°, 0 with a spherical wrist)"
            )
        T = T_base_flange.matrix
        configs = Configuration.all() if config is None else (config,)
        solutions: list[NDArray[np.float64]] = []
        margins = (0.0,) if self._exact_analytic else _SEED_ELBOW_MARGINS
        for c in configs:
            for margin in margins:
                seed = self._analytic(T, c, reference, margin)
                if seed is None:
                    break
                q = seed if self._exact_analytic else self._refine(T, seed, reference)
                if q is None or (not self._exact_analytic and not self._in_branch(q, c)):
                    continue  # near the stretched arm: seed further inside the branch
                if not any(float(np.abs(q - s).max()) <= 1e-9 for s in solutions):
                    solutions.append(q)
                break
        if reference is not None and not self._exact_analytic:
            # ``near`` is the best seed of all for the solution closest to it.
            q = self._refine(T, reference.copy(), reference)
            if q is not None and (config is None or self._in_branch(q, config)):
                solutions = [s for s in solutions if float(np.abs(q - s).max()) > 1e-9] + [q]
        return solutions

    def _in_branch(self, q: NDArray[np.float64], config: Configuration) -> bool:
        """Whether q is in ``config``; on the wrist singularity (q5 = 0) either wrist is."""
        found = self.configuration(q)
        wrist_ok = found.wrist == config.wrist or abs(q[4]) < 1e-9
        return found.shoulder == config.shoulder and found.elbow == config.elbow and wrist_ok

    def _turns(self, q: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """q and its variants with axes 4 and 6 turned by whole turns that stay within limits."""
        turns4 = [
            t
            for t in (0.0, -_TWO_PI, _TWO_PI)
            if self._q_min_tol[3] <= q[3] + t <= self._q_max_tol[3]
        ]
        turns6 = [
            t
            for t in (0.0, -_TWO_PI, _TWO_PI, -2 * _TWO_PI, 2 * _TWO_PI)
            if self._q_min_tol[5] <= q[5] + t <= self._q_max_tol[5]
        ]
        out = [q]
        for t4 in turns4:
            for t6 in turns6:
                if t4 or t6:
                    c = q.copy()
                    c[3] += t4
                    c[5] += t6
                    out.append(c)
        return out

    def _wrist_reach(self, T: NDArray[np.float64]) -> tuple[float, float, float]:
        """The wrist centre's distance from axis 2 and the range the arm reaches, m."""
        d6 = self._d[5]
        wrist = T[:3, 3] - d6 * T[:3, 2]
        radial = math.hypot(wrist[0], wrist[1])
        a2, L3 = self._a[1], math.hypot(self._a[2], self._d[3])
        distance = math.hypot(radial - self._a[0], wrist[2] - self._d[0])
        return float(distance), float(abs(a2 - L3)), float(a2 + L3)

    def _analytic(
        self,
        T: NDArray[np.float64],
        config: Configuration,
        near: NDArray[np.float64] | None,
        elbow_margin: float = 0.0,
    ) -> NDArray[np.float64] | None:
        """Closed form for the nominal-shaped part of the arm; None when out of reach.

        Wrist centre w = p − d6·z6. In the arm plane of axis 1 (θ1 puts the wrist
        centre on frame 1's x axis, ahead of or behind axis 1), with X radial
        from axis 2 and Y = −(w_z − d1) (frame 1's y points down):
        (X, Y) = a2·(cos θ2, sin θ2) + L3·(cos(θ2+θ3+φ'), sin(θ2+θ3+φ')),
        L3 = √(a3² + d4²), φ' = atan2(d4, a3); the law of cosines gives θ3.
        The wrist is R_3^6 = Rz(θ4)·Ry(−θ5)·Rz(θ6) (α4 = 90°, α5 = −90°).
        ``near`` (if given) resolves the wrist singularity and the 2π turns;
        ``elbow_margin`` keeps the seed that far (rad) from the stretched arm.
        """
        a1, d1, a2, d6, lateral, L3, phi = self._seed_geometry
        (_, _, r02, px, _, _, r12, py, _, _, r22, pz) = T[:3].ravel().tolist()
        px, py, pz = px - d6 * r02, py - d6 * r12, pz - d6 * r22
        radial = math.sqrt(max(px * px + py * py - lateral * lateral, 0.0))
        if config.shoulder == "back":
            radial = -radial
        # On axis 1 (the shoulder singularity) any θ1 will do: keep the one of ``near``.
        singular = 1e-12 if self._exact_analytic or near is None else _SEED_SINGULAR_M
        if abs(radial) > singular:
            theta1 = math.atan2(py, px) - math.atan2(lateral, radial)
        else:
            theta1 = (float(near[0]) if near is not None else 0.0) + self._offset_list[0]
        X = radial - a1
        Y = -(pz - d1)
        D2 = X * X + Y * Y
        cos_t = (D2 - a2 * a2 - L3 * L3) / (2.0 * a2 * L3)
        # A perturbed arm reaches a little beyond its nominal-shaped part: seed on the edge.
        slack = 1e-12 if self._exact_analytic else _SEED_REACH_SLACK
        if cos_t > 1.0 + slack or cos_t < -1.0 - slack:
            return None
        t = max(math.acos(max(-1.0, min(1.0, cos_t))), elbow_margin)  # θ3 + φ'
        # Elbow up is sin(θ3 + φ') > 0 unless the zero position lies on the other side of
        # the stretched arm (a KR6's forearm is 35 mm above axis 3, not below): then the sign
        # of `configuration` is turned, and so is this one.
        if (config.elbow == "down") == (self._elbow_sign > 0.0):
            t = -t
        theta3 = t - phi
        theta2 = math.atan2(Y, X) - math.atan2(L3 * math.sin(t), a2 + L3 * math.cos(t))
        # R_0^3 = Π Rz(θ_i)·Rx(α_i) over the model's own first three links; M = R_0^3ᵀ·R.
        R03 = _mul3(_mul3(self._rz_rx(0, theta1), self._rz_rx(1, theta2)), self._rz_rx(2, theta3))
        M = _mul3(_transpose3(R03), [row[:3] for row in T[:3].tolist()])
        (_, _, m02), (_, _, m12), (m20, m21, m22) = M
        s5 = math.hypot(m02, m12)
        c5 = m22
        off4, off5 = self._offset_list[3], self._offset_list[4]
        # Near the singularity a perturbed arm's seed cannot tell q4 from q6: take q4 from near.
        singular = _SINGULAR_SIN_Q5 if self._exact_analytic or near is None else _SEED_SINGULAR
        if s5 < singular:
            # Axes 4 and 6 aligned: keep axis 4 where ``near`` has it (else at 0).
            theta5 = 0.0 if c5 > 0.0 else math.pi
            theta4 = (float(near[3]) if near is not None else 0.0) + off4
            N = (_rz(theta4) @ _ry(-theta5)).T @ np.array(M)  # = Rz(θ6)
            theta6 = math.atan2(N[1, 0], N[0, 0])
        else:
            theta5 = math.atan2(s5, c5)  # ZYZ middle angle b = −θ5, two signs
            if (theta5 - off5 >= 0.0) != (config.wrist == "noflip"):
                theta5 = -theta5
            sb = -math.sin(theta5)
            theta4 = math.atan2(m12 / sb, m02 / sb)
            theta6 = math.atan2(m21 / sb, -m20 / sb)
        theta = np.array([theta1, theta2, theta3, theta4, theta5, theta6])
        return _normalise(self._coupling_inv @ (theta - self._offset), near)

    def _rz_rx(self, i: int, theta: float) -> list[list[float]]:
        """Rotation part of link i's DH matrix, Rz(θ)·Rx(α_i), as nested lists."""
        c, s = math.cos(theta), math.sin(theta)
        ca, sa = self._alpha_cs[i]
        return [[c, -s * ca, s * sa], [s, c * ca, -c * sa], [0.0, sa, ca]]

    def _refine(
        self,
        T_target: NDArray[np.float64],
        q0: NDArray[np.float64],
        near: NDArray[np.float64] | None,
    ) -> NDArray[np.float64] | None:
        """Damped Gauss-Newton on the full model from an analytic seed; None if it fails.

        From a good seed it converges quadratically (2-3 steps for millimetre
        perturbations); a step that does not shrink the error means no root nearby.
        """
        q = q0.copy()
        previous = math.inf
        for _ in range(_IK_MAX_ITERATIONS):
            F = self.frames(q)
            e = np.empty(6)
            e[:3] = T_target[:3, 3] - F[6, :3, 3]
            e[3:] = _rotation_error(T_target[:3, :3], F[6, :3, :3])
            position, rotation = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if position <= IK_POSITION_TOLERANCE_M and rotation <= IK_ROTATION_TOLERANCE_RAD:
                return _normalise(q, near)
            error = position + rotation
            if error >= previous:
                return None
            previous = error
            J = self.jacobian_from_frames(F)
            q = q + np.linalg.solve(J.T @ J + _IK_DAMPING * np.eye(6), J.T @ e)
        return None

    def inverse_near(
        self, T_base_flange: NDArray[np.float64], config: Configuration, near: ArrayLike
    ) -> NDArray[np.float64] | None:
        """One solution in ``config`` closest to ``near`` in turns; no limit check.

        The fast path for interpolators that already know the branch: a 4×4 array
        in, joint angles out, None when out of reach.
        """
        n = np.asarray(near, dtype=float)
        q = self._analytic(T_base_flange, config, n)
        if q is None or self._exact_analytic:
            return q
        return self._refine(T_base_flange, q, n)

    def __repr__(self) -> str:
        return f"SerialArm({self.name!r}, links={list(self.links)!r})"


def confdata_hint(confdata: Sequence[int]) -> tuple[Configuration, NDArray[np.float64]]:
    """The configuration and a ``near`` hint that make `SerialArm.inverse` honour ABB confdata.

    The hint puts axes 1, 4 and 6 in the middle of the quadrants cf1, cf4 and
    cf6, so the nearest solution in configuration cfx has each in its quadrant.
    """
    if len(confdata) != 4 or not all(isinstance(c, int) for c in confdata):
        raise ValueError(f"confdata must be four integers (cf1, cf4, cf6, cfx), got {confdata!r}")
    cf1, cf4, cf6, cfx = confdata
    quarter = math.pi / 2
    near = np.zeros(6)
    near[0], near[3], near[5] = ((c + 0.5) * quarter for c in (cf1, cf4, cf6))
    return Configuration.from_cfx(cfx), near


def _cross_rows(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise a × b for (n, 3) arrays; np.cross costs several times more on small arrays."""
    out = np.empty_like(b)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _mul3(A: list[list[float]], B: list[list[float]]) -> list[list[float]]:
    """3×3 product on nested lists: on this scalar path several times cheaper than numpy."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return [
        [
            a0 * b00 + a1 * b10 + a2 * b20,
            a0 * b01 + a1 * b11 + a2 * b21,
            a0 * b02 + a1 * b12 + a2 * b22,
        ]
        for a0, a1, a2 in A
    ]


def _transpose3(A: list[list[float]]) -> list[list[float]]:
    return [list(col) for col in zip(*A, strict=True)]


def _rz(t: float) -> NDArray[np.float64]:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(t: float) -> NDArray[np.float64]:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _wrap(angle: float, reference: float) -> float:
    """``angle`` plus the multiple of 2π that brings it closest to ``reference``."""
    return angle + 2 * math.pi * round((reference - angle) / (2 * math.pi))


def _normalise(q: NDArray[np.float64], near: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Axes 1, 2, 3, 5 into (−π, π]; axes 4 and 6 to the turn closest to ``near`` (else 0)."""
    reference = _ZERO6 if near is None else near * _WRIST_TURNS
    return q + _TWO_PI * np.round((reference - q) / _TWO_PI)


def _joints(value: ArrayLike, name: str = "joints_rad") -> NDArray[np.float64]:
    try:
        q = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 6 numbers in rad, got {value!r}") from exc
    if q.shape != (6,):
        raise ValueError(f"{name} must have shape (6,), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be finite, got {q.tolist()}")
    return q


def _irb4400_coupling() -> NDArray[np.float64]:
    C = np.eye(6)
    C[2, 1] = -1.0  # θ3 = q3 − q2 (appendix B: real link 3 angle = model θ2 + θ3)
    return C


def irb4400() -> SerialArm:
    """The nominal IRB4400 of thesis appendix B (m, rad); at q = 0 the flange is at
    (1.22, 0, 1.72) m with its z axis along base +x."""
    deg = math.pi / 180.0
    pi = math.pi
    links = [
        DHLink(alpha=-pi / 2, a=0.20, d=0.68, offset=0.0, q_min=-165 * deg, q_max=165 * deg),
        DHLink(alpha=0.0, a=0.89, d=0.0, offset=-pi / 2, q_min=-70 * deg, q_max=95 * deg),
        DHLink(alpha=-pi / 2, a=0.15, d=0.0, offset=0.0, q_min=-60 * deg, q_max=60 * deg),
        DHLink(alpha=pi / 2, a=0.0, d=0.88, offset=0.0, q_min=-200 * deg, q_max=200 * deg),
        DHLink(alpha=-pi / 2, a=0.0, d=0.0, offset=0.0, q_min=-120 * deg, q_max=120 * deg),
        DHLink(alpha=0.0, a=0.0, d=0.14, offset=pi, q_min=-400 * deg, q_max=400 * deg),
    ]
    return SerialArm(links, coupling=_irb4400_coupling(), name="IRB4400")
