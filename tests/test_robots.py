"""Robot models from the cell description: shipped, DH table, URDF (read by yourdfpy)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cell.celldesc import CellDescriptionError, load_cell
from cell.geometry import Pose
from cell.kinematics import irb4400
from cell.robots import robot_model
from cell.robots.catalog import kr6r900sixx, kr120r2500pro
from cell.robots.chain import ChainError, ChainJoint, arm_from_chain, chain_forward, urdf_from_arm
from cell.robots.urdf import arm_from_urdf

DEG = math.pi / 180.0
IRB4400_LIMITS = [(-165, 165), (-70, 95), (-60, 60), (-200, 200), (-120, 120), (-400, 400)]


def _random_q(arm, rng, n=60):
    for _ in range(n):
        yield rng.uniform(np.maximum(arm.q_min, -math.pi), np.minimum(arm.q_max, math.pi))


def test_the_irb4400_from_a_urdf_of_its_dh_table_has_the_same_forward_kinematics(
    tmp_path: Path,
) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    arm = irb4400()
    file = tmp_path / "irb4400.urdf"
    file.write_text(urdf_from_arm(arm))
    # the library's own forward kinematics: URDF joints are the model angles C·q
    urdf = yourdfpy.URDF.load(str(file), load_meshes=False)
    rng = np.random.default_rng(0)
    for q in _random_q(arm, rng):
        urdf.update_cfg(arm.coupling @ q)
        np.testing.assert_allclose(
            urdf.get_transform("flange", "base_link"), arm.forward_matrix(q), atol=1e-12
        )
    # the product's loader, given the coupling and the axis limits beside the URDF
    loaded = arm_from_urdf(
        file, coupling=arm.coupling, q_limits_rad=[(a * DEG, b * DEG) for a, b in IRB4400_LIMITS]
    )
    for q in _random_q(arm, rng):
        np.testing.assert_allclose(loaded.forward_matrix(q), arm.forward_matrix(q), atol=1e-12)
    np.testing.assert_allclose(loaded.q_min, arm.q_min)
    np.testing.assert_allclose(loaded.q_max, arm.q_max)
    # and its inverse is the analytic one of the IRB4400 family
    q = np.array([0.3, 0.2, -0.1, 0.5, 0.7, -0.4])
    T = Pose.from_matrix(arm.forward_matrix(q))
    np.testing.assert_allclose(loaded.inverse(T, config=arm.configuration(q), near=q), q, atol=1e-9)


def _kr120_chain():
    """KR120 R2500 PRO joint origins and axes as ROS-Industrial's kuka_kr120_support gives
    them (urdf/kr120r2500pro_macro.xacro), tool0 = flange turned 90° about y."""

    def T(x=0.0, y=0.0, z=0.0):
        M = np.eye(4)
        M[:3, 3] = [x, y, z]
        return M

    joints = [
        ChainJoint("a1", T(0, 0, 0.675), np.array([0, 0, -1.0]), -185 * DEG, 185 * DEG),
        ChainJoint("a2", T(0.35, 0, 0), np.array([0, 1.0, 0]), -155 * DEG, 35 * DEG),
        ChainJoint("a3", T(1.15, 0, 0), np.array([0, 1.0, 0]), -130 * DEG, 154 * DEG),
        ChainJoint("a4", T(1.0, 0, -0.041), np.array([-1.0, 0, 0]), -350 * DEG, 350 * DEG),
        ChainJoint("a5", T(), np.array([0, 1.0, 0]), -130 * DEG, 130 * DEG),
        ChainJoint("a6", T(), np.array([-1.0, 0, 0]), -350 * DEG, 350 * DEG),
    ]
    tip = T(0.215)
    tip[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    return joints, tip


def test_the_shipped_kr120_is_the_ros_industrial_chain() -> None:
    joints, tip = _kr120_chain()
    arm = kr120r2500pro()
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.uniform(-math.pi, math.pi, 6)
        np.testing.assert_allclose(arm.forward_matrix(q), chain_forward(joints, tip, q), atol=1e-12)
    converted = arm_from_chain(joints, tip)
    for q in _random_q(arm, rng, 20):
        np.testing.assert_allclose(converted.forward_matrix(q), arm.forward_matrix(q), atol=1e-12)
    # KUKA's home (A2 -90°, A3 90°, A5 90°): lower arm up, forearm ahead, the flange down
    home = arm.forward_matrix(np.radians([0, -90, 90, 0, 90, 0]))
    assert home[:3, 3] == pytest.approx([0.35 + 1.0, 0.0, 0.675 + 1.15 - 0.041 - 0.215], abs=1e-9)
    assert home[:3, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-9)  # tool0's z out of the flange


def test_the_shipped_kr6_is_the_ros_industrial_chain() -> None:
    """KR6 R900 sixx as kuka_kr6_support gives it (urdf/kr6r900sixx_macro.xacro)."""

    def T(x=0.0, y=0.0, z=0.0):
        M = np.eye(4)
        M[:3, 3] = [x, y, z]
        return M

    joints = [
        ChainJoint("a1", T(0, 0, 0.400), np.array([0, 0, -1.0]), -170 * DEG, 170 * DEG),
        ChainJoint("a2", T(0.025, 0, 0), np.array([0, 1.0, 0]), -190 * DEG, 45 * DEG),
        ChainJoint("a3", T(0.455, 0, 0), np.array([0, 1.0, 0]), -120 * DEG, 156 * DEG),
        ChainJoint("a4", T(0, 0, 0.035), np.array([-1.0, 0, 0]), -185 * DEG, 185 * DEG),
        ChainJoint("a5", T(0.420, 0, 0), np.array([0, 1.0, 0]), -120 * DEG, 120 * DEG),
        ChainJoint("a6", T(0.080, 0, 0), np.array([-1.0, 0, 0]), -350 * DEG, 350 * DEG),
    ]
    tip = T()
    tip[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    arm = kr6r900sixx()
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = rng.uniform(-math.pi, math.pi, 6)
        np.testing.assert_allclose(arm.forward_matrix(q), chain_forward(joints, tip, q), atol=1e-12)
    for _ in range(100):
        q = rng.uniform(arm.q_min * 0.9, arm.q_max * 0.9)
        q[4] = rng.uniform(0.2, 2.0) * rng.choice([-1, 1])
        pose = Pose.from_matrix(arm.forward_matrix(q))
        np.testing.assert_allclose(
            arm.inverse(pose, config=arm.configuration(q), near=q), q, atol=1e-8
        )


def test_the_kr120_has_the_analytic_inverse() -> None:
    arm = kr120r2500pro()
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(arm.q_min * 0.9, arm.q_max * 0.9)
        q[3], q[5] = rng.uniform(-3, 3, 2)
        q[4] = rng.uniform(0.2, 2.0) * rng.choice([-1, 1])
        T = Pose.from_matrix(arm.forward_matrix(q))
        np.testing.assert_allclose(
            arm.inverse(T, config=arm.configuration(q), near=q), q, atol=1e-8
        )


def test_a_chain_dh_cannot_express_is_refused() -> None:
    joints, tip = _kr120_chain()
    shifted = [
        ChainJoint(
            "a1", np.eye(4) + np.pad([[0, 0, 0, 0.1]], ((0, 3), (0, 0))), joints[0].axis, -1, 1
        ),
        *joints[1:],
    ]
    with pytest.raises(ChainError, match="axis 1"):
        arm_from_chain(shifted, tip)
    tilted = tip.copy()
    tilted[:3, :3] = np.eye(3)
    with pytest.raises(ChainError, match="tip's z"):
        arm_from_chain(joints, tilted)


def _cell_file(tmp_path: Path, robot: str) -> Path:
    file = tmp_path / "cell.toml"
    file.write_text(f'schema = "cell-description/1"\n[robot]\nid = "r1"\n{robot}\n')
    return file


def test_the_cell_description_names_a_shipped_model(tmp_path: Path) -> None:
    cell = load_cell(_cell_file(tmp_path, 'model = "KR120R2500PRO"'))
    assert robot_model(cell.robot).name == "KR120R2500PRO"
    assert robot_model(load_cell().robot).name == "IRB4400"


def test_the_cell_description_gives_a_dh_table(tmp_path: Path) -> None:
    rows = "\n".join(
        f"[[robot.kinematics.dh]]\nalpha_rad = {k.alpha!r}\na_m = {k.a!r}\nd_m = {k.d!r}\n"
        f"offset_rad = {k.offset!r}\nq_min_rad = {k.q_min!r}\nq_max_rad = {k.q_max!r}"
        for k in irb4400().links
    )
    coupling = "coupling = " + str(irb4400().coupling.tolist())
    cell = load_cell(
        _cell_file(tmp_path, f'model = "mine"\n[robot.kinematics]\n{coupling}\n{rows}')
    )
    arm = robot_model(cell.robot)
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(arm.forward_matrix(q), irb4400().forward_matrix(q), atol=1e-15)


def test_the_cell_description_gives_a_urdf_beside_it(tmp_path: Path) -> None:
    pytest.importorskip("yourdfpy")
    (tmp_path / "arm.urdf").write_text(urdf_from_arm(kr120r2500pro()))
    cell = load_cell(
        _cell_file(tmp_path, 'model = "kr120-urdf"\n[robot.kinematics]\nurdf = "arm.urdf"')
    )
    assert Path(cell.robot.kinematics.urdf).is_absolute()
    arm = robot_model(cell.robot)
    q = np.array([0.1, -0.9, 1.2, 0.4, 0.5, 0.6])
    # the URDF's joints are the model angles: the KR120's signs are folded in
    np.testing.assert_allclose(
        arm.forward_matrix(kr120r2500pro().coupling @ q),
        kr120r2500pro().forward_matrix(q),
        atol=1e-12,
    )


@pytest.mark.parametrize(
    ("robot", "message"),
    [
        ('model = "KR6"', "not a shipped model"),
        ('model = "x"\n[robot.kinematics]\nurdf = "a.urdf"\ndh = []', "exactly one"),
    ],
)
def test_a_robot_the_description_cannot_give_is_named(
    tmp_path: Path, robot: str, message: str
) -> None:
    with pytest.raises(CellDescriptionError, match=message):
        load_cell(_cell_file(tmp_path, robot))


def test_a_missing_urdf_is_named(tmp_path: Path) -> None:
    pytest.importorskip("yourdfpy")
    cell = load_cell(_cell_file(tmp_path, 'model = "x"\n[robot.kinematics]\nurdf = "none.urdf"'))
    with pytest.raises(ChainError, match=r"none\.urdf"):
        robot_model(cell.robot)
