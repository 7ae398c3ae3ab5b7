"""The corrected program in the robots' languages: KUKA KRL and ABB RAPID (seed 002, 3.3.4)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.correction import Program
from cell.correction.export import to_krl, to_rapid
from cell.geometry import Pose

T_WORLD_BASE = Pose.from_quat([3.6, 0.0, -1.0], [0.0, 0.0, 0.0, 1.0])
TOOL = Pose.from_quat([0.0, 0.0, 0.35], [1.0, 0.0, 0.0, 0.0])


def _program() -> Program:
    positions = np.column_stack([np.full(5, 2.4), np.linspace(0.1, -0.1, 5), np.full(5, -0.46)])
    quats = Rotation.from_euler("y", [[180.0]] * 5, degrees=True).as_quat(scalar_first=True)
    return Program.from_points(positions, 1.72 / 60.0, 2.0, quats)


def _base(program: Program, k: int) -> Pose:
    R = program.rotations[k]
    world = Pose.from_quat(
        program.positions_m[k], Rotation.from_matrix(R).as_quat(scalar_first=True)
    )
    return T_WORLD_BASE.inv() @ world


def test_krl_has_every_point_in_base_at_the_feed():
    program = _program()
    text = to_krl(program, T_WORLD_BASE, TOOL, "contour-1", 2.0)
    assert text.startswith("DEF contour_1()")
    frames = re.findall(
        r"LIN \{X ([-\d.]+),Y ([-\d.]+),Z ([-\d.]+),A ([-\d.]+),B ([-\d.]+),C ([-\d.]+)\}", text
    )
    assert len(frames) == program.n_points
    for k, frame in enumerate(frames):
        x, y, z, a, b, c = (float(v) for v in frame)
        expected = _base(program, k)
        assert_allclose([x, y, z], 1e3 * expected.position, atol=1e-3)
        R = Rotation.from_euler("ZYX", [a, b, c], degrees=True).as_matrix()
        assert_allclose(R, expected.rotation_matrix, atol=1e-5)
    assert f"$VEL.CP = {program.speed_mps:.6f}" in text
    assert "WAIT SEC 2" in text
    assert text.count("C_DIS") == program.n_points - 2


def test_rapid_has_every_point_as_a_robtarget_and_movel():
    program = _program()
    text = to_rapid(program, T_WORLD_BASE, TOOL, "contour", 2.0, tool_mass_kg=12.0)
    number = r"([-\d.]+)"
    position = ",".join([number] * 3)
    quaternion = ",".join([number] * 4)
    targets = re.findall(rf"CONST robtarget p(\d+) := \[\[{position}\],\[{quaternion}\]", text)
    assert len(targets) == program.n_points
    for k, (_, *numbers) in enumerate(targets):
        x, y, z, *q = (float(v) for v in numbers)
        expected = _base(program, k)
        assert_allclose([x, y, z], 1e3 * expected.position, atol=1e-3)
        turn = Rotation.from_quat(q, scalar_first=True) * expected.rotation.inv()
        assert turn.magnitude() < 1e-6
    assert text.count("MoveL ") == program.n_points
    assert "vFeed := [28.667,500,5000,1000]" in text
    assert "ConfL \\Off;" in text
    assert "[12,[0,0,0]" in text


@pytest.mark.parametrize("name", ["7up", "a b"])
def test_identifiers_are_valid_in_both_languages(name):
    text = to_rapid(_program(), T_WORLD_BASE, TOOL, name)
    ident = re.search(r"PROC (\w+)\(\)", text).group(1)
    assert re.fullmatch(r"[A-Za-z]\w*", ident)
