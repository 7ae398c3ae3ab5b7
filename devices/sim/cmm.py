"""The simulated optical CMM: Creaform C-track, the dual-camera sensor of seed 002.

Seed 002, 2.2.2 and 3.3.1: the C-track measures the tool's target frame (X, Y, Z and
A, B, C) at 30 Hz; its accuracy is ±0.15 mm, and a statistical study gave a standard
deviation of 0.05 mm, the σ the smoothing is held against (3.3.3). It stands in the cell
as a tracker does: world is its frame, the target frame it follows is the reflector's
(on c1, c2 or the chuck), and `devices.sim.tracker.SimTracker` samples it, so the tracker
agent, the stream and the controller serve it unchanged (``[tracker] model = "C-track"``).

Its error model in the tracker's terms: per coordinate a white part of σ = 0.05 mm (what
the seed measured sample to sample), and a smaller session bias that varies smoothly with
the direction (0.025 mm 1σ, so bias and white stay within the ±0.15 mm accuracy at 2σ);
no floor vibration (it is in the white part the seed measured); the same σ moving or still
(the seed's σ is the one measured during machining). Orientation: 0.1 mrad white, an
assumption for a target frame of about 100 mm seen at 2-3 m. Its range is the measuring
volume's depth, an assumption for a C-track 780 (1.5 to 4 m); an optical target frame is
seen within ±60° of its axis (assumption).
"""

from __future__ import annotations

import math

from devices.sim.tracker import TrackerSpec

__all__ = ["CTRACK", "CTRACK_SIGMA_M"]

CTRACK_SIGMA_M = 0.05e-3
"""Seed 002, 2.2.2: the C-track's standard deviation, per coordinate."""

_WHITE = 0.8  # share of the variance that is white: σ_white = CTRACK_SIGMA_M exactly
_TOTAL_M = CTRACK_SIGMA_M / math.sqrt(_WHITE)
_ORIENTATION_WHITE_RAD = 0.1e-3

CTRACK = TrackerSpec(
    model="C-track",
    dof=6,
    sample_rate_hz=30.0,  # seed 3.3.1
    distance_range_m=(1.5, 4.0),  # assumption: the C-track 780's measuring depth
    azimuth_limit_rad=math.radians(40.0),  # assumption: the cameras' field of view
    elevation_range_rad=(math.radians(-35.0), math.radians(35.0)),
    acceptance_half_angle_rad=math.radians(60.0),
    radial_sigma=(_TOTAL_M, 0.0),
    lateral_sigma=(_TOTAL_M, 0.0),
    adm_bias_cap_m=math.inf,  # no distance meter: the depth bias is the stereo's own
    orientation_sigma_rad=_ORIENTATION_WHITE_RAD / math.sqrt(_WHITE),
    orientation_range_m=(1.5, 4.0),
    position_split=(1.0 - _WHITE, 0.0, _WHITE),
    orientation_split=(1.0 - _WHITE, 0.0, _WHITE),
    slow_sigma_factor=1.0,
    fast_sigma_factor=1.0,
    reacquire_s=0.1,  # an optical target is seen again at the next frames
    acquire_max_speed_mps=1.0,
)
"""Creaform C-track (seed 002): 6DOF at 30 Hz, σ = 0.05 mm per coordinate."""
