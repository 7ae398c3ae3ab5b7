"""The 1.5-inch ball prism (SMR) that the operator places on surfaces, as the simulation sees it.

Thesis 6.2-6.3 probe surfaces with a 1.5-inch ball prism (radius r = 19.05 mm) while the
6DOF reflector stays where it is: the tracker measures the ball's centre, which lies r off
the surface touched. The simulated operator places the ball on a *site*, a feature of a body
with two coordinates on it, and the ball's centre follows from the body's true pose (so a
ball on the drill's bushing moves with the robot). Every site is given in the body's own
frame; lengths in metres.

- drill frame (the plate, z into it): ``top`` at (x, y): centre (u, v, −r) (eq. 6.15);
  ``front``, the side x = 0, at (y, z): (−r, u, v) (eq. 6.16); ``upper``, the side y = 0,
  at (x, z): (u, −r, v) (eq. 6.17); ``hole``, a drilled hole's entry: on its axis,
  √(r² − ρ²) above the plate (ρ the hole's radius);
- ``bushing`` (z the drilling direction): ``tip``, the chamfered hole: (0, 0, r − d)
  (eq. 6.10); ``front``, its face, at the contact (x, y): (u, v, r) (eq. 6.11); ``sleeve``,
  its cylinder, at (angle, z < 0): ((r_s + r)·cos u, (r_s + r)·sin u, v) (eq. 6.12);
- a male Capto (a module's, the frame's, c1, c2; z out of its face): ``face`` at the
  contact (x, y): (u, v, r); ``flat0``-``flat2``, its polygon's flats, at (along the flat,
  height): (w + r)·n_j + u·t_j + (0, 0, v).

The geometry of the bushing and the Capto is an assumption of the simulation, stated in
`SmrGeometry` (a 6 mm bushing hole chamfered 0.3 mm, a Capto C6 with a tri-lobe polygon of
three flats 22 mm from its axis); the controller's fits do not know it (the sink depth d
and the sleeve radius r_s are fitted), except the flats' distance, which is the Capto's
standard dimension.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.calibration.adapter import CAPTO_C6, CaptoGeometry
from cell.celldesc import CellDescription
from devices.sim.truth import SimWorldError

__all__ = [
    "BUSHING_FEATURES",
    "CAPTO_FEATURES",
    "FRAME_FEATURES",
    "GEOMETRY",
    "SMR_RADIUS_M",
    "SmrGeometry",
    "SmrSite",
    "ball_centre",
    "hole_ball_height_m",
    "site_body",
    "site_refusal",
]

SMR_RADIUS_M = 0.01905
"""The 1.5-inch ball prism (thesis 6.2.1)."""

CAPTO_FEATURES = ("face", "flat0", "flat1", "flat2")
FRAME_FEATURES = ("top", "front", "upper", "hole")
BUSHING_FEATURES = ("tip", "front", "sleeve")


@dataclass(frozen=True)
class SmrGeometry:
    """The surfaces the simulated ball can touch (assumptions; SI units)."""

    ball_radius_m: float = SMR_RADIUS_M
    # The bushing (thesis fig. 6.2): a 6 mm hole chamfered "some tenths of a millimetre".
    bushing_hole_radius_m: float = 3.0e-3
    bushing_chamfer_m: float = 0.3e-3
    bushing_face_radius_m: float = 12e-3
    bushing_sleeve_radius_m: float = 10e-3
    bushing_sleeve_z_m: tuple[float, float] = (-0.06, -0.005)
    # A male Capto C6 (`cell.calibration.adapter.CAPTO_C6`): the face, three flats.
    capto: CaptoGeometry = CAPTO_C6

    @property
    def bushing_sink_m(self) -> float:
        """d of eq. 6.10: how far the ball sinks below r into the chamfered tip hole."""
        edge = self.bushing_hole_radius_m + self.bushing_chamfer_m
        return self.ball_radius_m - math.sqrt(self.ball_radius_m**2 - edge**2)

    def flat_axes(self, j: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The outward normal and the direction along flat ``j``, in the capto's frame."""
        return self.capto.flat_axes(j)


GEOMETRY = SmrGeometry()


@dataclass(frozen=True)
class SmrSite:
    """Where the operator puts the ball: ``feature`` of ``body`` at (u, v) on it (m or rad).

    ``body`` is a module id or the drill frame id (their Capto, and for the frame its plate),
    ``bushing`` or ``c1``/``c2``; ``hole`` names a drilled hole for the feature ``hole``.
    """

    body: str
    feature: str
    u: float = 0.0
    v: float = 0.0
    hole: str | None = None

    def label(self) -> str:
        what = f"{self.body}.{self.feature}"
        return f"{what} {self.hole}" if self.hole else f"{what} at ({self.u:.4g}, {self.v:.4g})"


def hole_ball_height_m(diameter_m: float, ball_radius_m: float = SMR_RADIUS_M) -> float:
    """How far above the plate the ball's centre sits on a hole's edge: √(r² − ρ²)."""
    rho = diameter_m / 2.0
    if rho >= ball_radius_m:
        raise SimWorldError(
            f"a {diameter_m * 1e3:g} mm hole is wider than the ball: it falls through"
        )
    return math.sqrt(ball_radius_m**2 - rho**2)


def site_body(site: SmrSite, cell: CellDescription) -> str:
    """The truth body whose pose carries the ball: ``frame``, ``<frame>.capto``, ``bushing``,
    ``<module>.capto``, ``c1`` or ``c2``."""
    frame = cell.drill_frame.id if cell.drill_frame is not None else None
    if site.body == "bushing":
        return "bushing"
    if site.body in ("c1", "c2"):
        return site.body
    if site.body == frame:
        return "frame" if site.feature in ("top", "front", "upper", "hole") else f"{frame}.capto"
    return f"{site.body}.capto"


def _in(value: float, low: float, high: float) -> bool:
    return low - 1e-12 <= value <= high + 1e-12


def site_refusal(
    site: SmrSite,
    cell: CellDescription,
    *,
    reflector_on: str | None,
    docked: Collection[str] = (),
    tool: str | None = None,
    drilled: Collection[str] = (),
    geometry: SmrGeometry = GEOMETRY,
) -> str | None:
    """Why the operator cannot put the ball on ``site`` now, or None if they can."""
    modules = [m.id for m in cell.modules]
    frame = cell.drill_frame
    frame_id = frame.id if frame is not None else None
    bodies = ["bushing", "c1", "c2", *modules, *([frame_id] if frame_id else [])]
    if site.body not in bodies:
        return f"no body {site.body!r} for the ball; bodies: {', '.join(bodies)}"
    if site.body == "bushing":
        features: Sequence[str] = BUSHING_FEATURES
    elif site.body == frame_id:
        features = (*CAPTO_FEATURES, *FRAME_FEATURES)
    else:
        features = CAPTO_FEATURES
    if site.feature not in features:
        return f"{site.body} has no feature {site.feature!r}; features: {', '.join(features)}"
    g = geometry
    if site.body == "bushing":
        if tool != "drill":
            return "the ball cannot touch the bushing: the drill is not in the chuck"
        if site.feature == "front":
            rho = math.hypot(site.u, site.v)
            edge = g.bushing_hole_radius_m + g.bushing_chamfer_m
            if not _in(rho, edge, g.bushing_face_radius_m):
                return (
                    f"bushing face point {rho * 1e3:.1f} mm from the axis: the face spans "
                    f"{edge * 1e3:.1f}-{g.bushing_face_radius_m * 1e3:.1f} mm"
                )
        if site.feature == "sleeve" and not _in(site.v, *g.bushing_sleeve_z_m):
            low, high = g.bushing_sleeve_z_m
            return (
                f"bushing sleeve point at z = {site.v * 1e3:.1f} mm: the sleeve spans "
                f"{low * 1e3:.0f} to {high * 1e3:.0f} mm"
            )
        return None
    if site.feature in CAPTO_FEATURES:
        capto = site.body
        if reflector_on == capto:
            return f"the reflector's adapter sits on the Capto of {capto}: take it off first"
        if capto in docked:
            return f"the robot's chuck is docked on the Capto of {capto}"
        if site.feature == "face":
            rho = math.hypot(site.u, site.v)
            if rho > g.capto.face_radius_m:
                return (
                    f"Capto face point {rho * 1e3:.1f} mm from the axis: the face ends at "
                    f"{g.capto.face_radius_m * 1e3:.1f} mm"
                )
        elif abs(site.u) > g.capto.flat_half_length_m or not _in(
            site.v, 0.0, g.capto.flat_height_m
        ):
            return (
                f"Capto {site.feature} point ({site.u * 1e3:.1f}, {site.v * 1e3:.1f}) mm is "
                f"off the flat (±{g.capto.flat_half_length_m * 1e3:.0f} mm along it, "
                f"0-{g.capto.flat_height_m * 1e3:.0f} mm high)"
            )
        return None
    assert frame is not None
    size_x, size_y = frame.plate_size_m
    thickness = frame.plate_thickness_m
    if site.feature == "hole":
        if site.hole not in drilled:
            done = ", ".join(drilled) or "none"
            return f"hole {site.hole!r} of {frame.id} has not been drilled (drilled: {done})"
        return None
    u_range = {"top": size_x, "front": size_y, "upper": size_x}[site.feature]
    v_range = size_y if site.feature == "top" else thickness
    if not (_in(site.u, 0.0, u_range) and _in(site.v, 0.0, v_range)):
        return (
            f"{frame.id} {site.feature} point ({site.u * 1e3:.1f}, {site.v * 1e3:.1f}) mm is off "
            f"the plate ({u_range * 1e3:.0f} × {v_range * 1e3:.0f} mm there)"
        )
    return None


def ball_centre(
    site: SmrSite,
    T_world_body: NDArray[np.float64],
    *,
    hole_xy_m: tuple[float, float] | None = None,
    hole_diameter_m: float = 6e-3,
    geometry: SmrGeometry = GEOMETRY,
) -> NDArray[np.float64]:
    """The ball's centre in world, on ``site`` of the body at ``T_world_body`` (4×4).

    For a ``hole``, ``hole_xy_m`` is where it was truly drilled (its entry, frame x, y).
    """
    g = geometry
    r = g.ball_radius_m
    u, v = site.u, site.v
    feature = site.feature
    if site.body == "bushing":
        if feature == "tip":
            local = np.array([0.0, 0.0, r - g.bushing_sink_m])
        elif feature == "front":
            local = np.array([u, v, r])
        else:
            rho = g.bushing_sleeve_radius_m + r
            local = np.array([rho * math.cos(u), rho * math.sin(u), v])
    elif feature == "face":
        local = np.array([u, v, r])
    elif feature.startswith("flat"):
        normal, along = g.flat_axes(int(feature[4:]))
        local = (g.capto.flat_distance_m + r) * normal + u * along + np.array([0.0, 0.0, v])
    elif feature == "top":
        local = np.array([u, v, -r])
    elif feature == "front":
        local = np.array([-r, u, v])
    elif feature == "upper":
        local = np.array([u, -r, v])
    elif feature == "hole":
        if hole_xy_m is None:
            raise SimWorldError(f"{site.label()}: where was it drilled?")
        height = hole_ball_height_m(hole_diameter_m, r)
        local = np.array([hole_xy_m[0], hole_xy_m[1], -height])
    else:
        raise SimWorldError(f"unknown SMR feature {feature!r}")
    return T_world_body[:3, :3] @ local + T_world_body[:3, 3]
