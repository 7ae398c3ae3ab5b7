"""The cutting process: force from the material actually removed (seed 002, 2.2.1 and 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from devices.sim.machining import (
    CuttingModel,
    MachiningProcess,
    MachiningSpec,
    PartSpec,
    machining_spec,
)

FEED = 1.72 / 60.0
PART = PartSpec(
    centre_m=(0.0, 0.0),
    radius_m=1.0,
    z_top_m=0.0,
    start_deg=-5.0,
    end_deg=5.0,
    stock_variation_m=0.0,
)


def _tcp(angle_deg: float, offset_m: float = 0.0, tip_z: float = -0.01) -> np.ndarray:
    """The cutter's tip on the programmed path (the edge plus the tool radius) at an angle,
    ``offset_m`` further into the part; the tool pointing down."""
    r = PART.radius_m + 0.005 - offset_m
    a = math.radians(angle_deg)
    T = np.diag([-1.0, 1.0, -1.0, 1.0])  # tool z down
    T[:3, 3] = [r * math.cos(a), r * math.sin(a), tip_z]
    return T


def _cut(process, angles, offset_m=0.0, spindle=True, tip_z=-0.01, speed=FEED):
    forces = []
    for angle in angles:
        a = math.radians(angle)
        velocity = speed * np.array([-math.sin(a), math.cos(a), 0.0])
        force, _ = process.step(_tcp(angle, offset_m, tip_z), velocity, spindle)
        forces.append(force)
    return np.array(forces)


def _path_frame(angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    a = math.radians(angle_deg)
    tangent = np.array([-math.sin(a), math.cos(a), 0.0])
    into_wall = -np.array([math.cos(a), math.sin(a), 0.0])
    return tangent, into_wall


def test_nominal_engagement_gives_the_seeds_forces():
    process = MachiningProcess(MachiningSpec(part=PART))
    angles = np.arange(-4.0, 4.0, 0.005)
    forces = _cut(process, angles)
    tangent, into = _path_frame(angles[-1])
    assert process.last.radial_m == pytest.approx(5.25e-3, abs=1e-6)
    assert forces[-1] @ tangent == pytest.approx(-90.0, rel=1e-3)  # against the feed
    assert forces[-1] @ into == pytest.approx(46.0, rel=1e-3)  # draws the tool in


def test_force_follows_the_material_removed():
    """1 mm deeper removes 6.25 mm instead of 5.25: the force grows in proportion."""
    deeper = MachiningProcess(MachiningSpec(part=PART))
    forces = _cut(deeper, np.arange(-4.0, 0.0, 0.005), offset_m=1e-3)
    tangent, _ = _path_frame(-0.005)
    assert deeper.last.radial_m == pytest.approx(6.25e-3, abs=1e-6)
    assert -forces[-1] @ tangent == pytest.approx(90.0 * 6.25 / 5.25, rel=1e-3)


def test_material_once_removed_is_gone():
    """A second pass on the same path cuts air; 0.5 mm deeper it cuts only that."""
    process = MachiningProcess(MachiningSpec(part=PART))
    _cut(process, np.arange(-4.0, 4.0, 0.005))
    angles = np.arange(-3.0, 3.0, 0.005)
    again = _cut(process, angles)
    assert np.abs(again).max() < 0.05  # N: what the edge map's 0.2 mm grid leaves
    deeper = _cut(process, angles, offset_m=0.5e-3)
    tangent, _ = _path_frame(angles[-1])
    assert -deeper[-1] @ tangent == pytest.approx(90.0 * 0.5 / 5.25, rel=0.01)


def test_machined_edge_is_where_the_tool_cut():
    process = MachiningProcess(MachiningSpec(part=PART))
    _cut(process, np.arange(-6.0, 6.0, 0.005), offset_m=0.2e-3)
    _, error = process.part.shape_error_m()
    assert_allclose(error, -0.2e-3, atol=2e-6)


def test_no_force_without_feed_spindle_or_laminate():
    for kwargs in ({"spindle": False}, {"speed": 0.0}, {"tip_z": 0.05}):
        process = MachiningProcess(MachiningSpec(part=PART))
        forces = _cut(process, np.arange(-4.0, 0.0, 0.01), **kwargs)
        assert np.abs(forces).max() == 0.0


def test_half_the_laminate_half_the_force():
    process = MachiningProcess(MachiningSpec(part=PART))
    forces = _cut(process, np.arange(-4.0, 0.0, 0.005), tip_z=-0.003)
    tangent, _ = _path_frame(-0.005)
    assert process.last.axial_m == pytest.approx(3e-3)
    assert -forces[-1] @ tangent == pytest.approx(45.0, rel=1e-3)


def test_down_milling_pushes_the_tool_off_the_wall():
    spec = MachiningSpec(CuttingModel(draws_in=False), PART)
    forces = _cut(MachiningProcess(spec), np.arange(-4.0, 0.0, 0.005))
    _, into = _path_frame(-0.005)
    assert forces[-1] @ into == pytest.approx(-46.0, rel=1e-3)


def test_spec_from_the_cell_description_names_unknown_fields():
    spec = machining_spec({"part": {"radius_m": 2.0}, "cutting": {"feed_force_N": 80.0}}, 7)
    assert (spec.part.radius_m, spec.part.seed, spec.cutting.feed_force_N) == (2.0, 7, 80.0)
    with pytest.raises(ValueError, match=r"\[sim.machining.part\].*known fields"):
        machining_spec({"part": {"radius": 2.0}})
    with pytest.raises(ValueError, match="it takes"):
        machining_spec({"tool": {}})
