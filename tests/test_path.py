"""Tool paths (`cell.path`): lines, arcs through three points, circles, blended polylines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.path import Arc, Line, ToolPath, circle_in_plane


def test_arc_through_three_points_passes_through_them_in_order():
    rng = np.random.default_rng(0)
    for _ in range(30):
        centre = rng.normal(size=3)
        R = Rotation.random(random_state=rng).as_matrix()
        radius = rng.uniform(0.05, 1.0)
        angles = np.sort(rng.uniform(0.1, 2 * math.pi - 0.1, 2))
        pts = [centre + radius * R @ [math.cos(a), math.sin(a), 0.0] for a in (0.0, *angles)]
        arc = Arc.through(*pts)
        assert arc.radius_m == pytest.approx(radius, rel=1e-9)
        assert_allclose(arc.centre, centre, atol=1e-9)
        assert_allclose(arc.end, pts[2], atol=1e-9)
        assert arc.sweep_rad == pytest.approx(angles[1], abs=1e-9)
        # the via point lies on the arc before its end
        via_s = angles[0] * radius
        assert_allclose(arc.position(via_s), pts[1], atol=1e-9)


def test_arc_refuses_collinear_points():
    with pytest.raises(ValueError, match="one line"):
        Arc.through([0, 0, 0], [1, 0, 0], [2, 0, 0])


def test_circle_in_plane_is_a_circle_with_its_tangent_and_curvature():
    arc = circle_in_plane([1.0, 0.0, 1.0], 0.6, [0.0, -1.0, 1.0], [1.0, 0.0, 0.0], -2 * math.pi)
    n = np.array([0.0, -1.0, 1.0]) / math.sqrt(2)
    for s in np.linspace(0.0, arc.length_m, 17):
        p = arc.position(s)
        assert np.linalg.norm(p - arc.centre) == pytest.approx(0.6)
        assert float((p - arc.centre) @ n) == pytest.approx(0.0, abs=1e-12)
        ds = 1e-6
        numeric = (arc.position(s + ds) - arc.position(s - ds)) / (2 * ds)
        assert_allclose(arc.tangent(s), numeric / np.linalg.norm(numeric), atol=1e-6)
    assert arc.length_m == pytest.approx(2 * math.pi * 0.6)
    assert arc.curvature(0.0) == pytest.approx(1 / 0.6)


def test_segments_must_join_and_rotations_match():
    a, b = Line([0, 0, 0], [1, 0, 0]), Line([1, 0.01, 0], [1, 1, 0])
    with pytest.raises(ValueError, match=r"starts 10\.000 mm"):
        ToolPath.constant([a, b], np.eye(3))
    with pytest.raises(ValueError, match="needs 2 rotations"):
        ToolPath([a], np.eye(3)[None])


def test_orientation_is_slerped_by_arc_length():
    R1 = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()
    path = ToolPath([Line([0, 0, 0], [1, 0, 0])], [np.eye(3), R1])
    half = Rotation.from_matrix(path.rotation_matrix(0.5)).as_rotvec()
    assert_allclose(half, [0.0, 0.0, 0.2], atol=1e-12)
    assert path.rotation_rate(0.3) == pytest.approx(0.4)


def test_a_zone_blends_a_polylines_corners_with_tangent_arcs():
    poses = []
    for p in ([0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0.2, 0.1, 0]):
        T = np.eye(4)
        T[:3, 3] = p
        poses.append(T)
    sharp = ToolPath.polyline(poses)
    assert len(sharp.corners()) == 2
    blended = ToolPath.polyline(poses, zone_m=0.01)
    assert blended.corners() == []
    assert blended.length_m < sharp.length_m
    assert_allclose(blended.position(0.0), [0, 0, 0])
    assert_allclose(blended.position(blended.length_m), [0.2, 0.1, 0.0], atol=1e-12)
    # a 90° corner blended 10 mm before it: an arc of 10 mm radius
    arcs = [s for s in blended.segments if isinstance(s, Arc)]
    assert [a.radius_m for a in arcs] == pytest.approx([0.01, 0.01])


def test_transformed_is_the_same_path_in_another_frame():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    T[:3, 3] = [2.0, -1.0, 0.5]
    path = ToolPath.constant(
        [Line([0, 0, 0], [0.1, 0, 0]), Arc([0.1, 0.1, 0], [0.1, 0, 0], [0, 0, 1], math.pi)],
        np.eye(3),
    )
    moved = path.transformed(T)
    for s in np.linspace(0.0, path.length_m, 11):
        assert_allclose(moved.pose(s), T @ path.pose(s), atol=1e-12)
