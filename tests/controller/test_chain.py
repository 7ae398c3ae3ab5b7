"""cell.controller.chain: where each relation comes from, and L, R and the command of P."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pytransform3d import transformations as pt

from cell.celldesc import load_cell
from cell.controller.chain import Need, PointChain, Relations
from cell.controller.errors import MissingRelationError
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.store import Store
from cell.tasks.references import Offset, References

CELL = load_cell()
rng = np.random.default_rng(0)


def random_pose(scale_m: float = 1.0) -> Pose:
    return Pose.from_rotvec(rng.normal(0, scale_m, 3), rng.normal(0, 0.5, 3))


@pytest.fixture
def store(tmp_path: Path) -> Store:
    with Store.open(tmp_path / "runs") as opened:
        yield opened


def test_a_calibration_outranks_the_task_file_which_outranks_the_cell(store: Store) -> None:
    file_offset = Pose.from_translation([0.0, -0.1, 0.06])
    references = References(
        offsets=(
            Offset(from_="flange", to="c2", pose=PoseModel.from_pose(file_offset), sourceline=7),
        )
    )
    relations = Relations(CELL, references, store)
    nominal = CELL.robot.mounts["c2"].to_pose()
    assert relations.get("T_flange_c1").pose.isclose(CELL.robot.mounts["c1"].to_pose())
    assert "nominal" in relations.get("T_flange_c1").source
    assert relations.get("T_flange_c2").pose.isclose(file_offset)
    assert relations.get("T_flange_c2").source == "nominal: task file line 7"
    assert not file_offset.isclose(nominal)
    calibrated = Pose.from_translation([0.001, -0.1, 0.05])
    saved = store.save_calibration("T_flange_c2", calibrated)
    relation = relations.get("T_flange_c2")
    assert relation.pose.isclose(calibrated)
    assert [s.id for s in relation.saved] == [saved.id]
    assert [s.id for s in relations.used] == [saved.id]


def test_a_missing_relation_says_where_to_add_it(store: Store) -> None:
    cell = CELL.model_copy(update={"drill": None})
    relations = Relations(cell, References(), store)
    with pytest.raises(
        MissingRelationError, match=r"T_capto_bushing is unknown.*\[drill\] bushing"
    ):
        relations.get("T_capto_bushing")


def test_the_reflector_on_a_mount_is_the_calibration_for_that_mount_only(store: Store) -> None:
    relations = Relations(CELL, References(), store)
    nominal = CELL.robot.mounts["c2"].to_pose() @ CELL.tracker.reflector_adapter.to_pose()
    assert relations.flange_reflector("c2").pose.isclose(nominal)
    calibrated = nominal @ Pose.from_translation([1e-4, 0.0, 0.0])
    store.save_calibration("T_flange_reflector", calibrated, detail={"mount": "c2"})
    assert relations.flange_reflector("c2").pose.isclose(calibrated)
    c1 = CELL.robot.mounts["c1"].to_pose() @ CELL.tracker.reflector_adapter.to_pose()
    assert relations.flange_reflector("c1").pose.isclose(c1)
    with pytest.raises(ValueError, match="c1 or c2"):
        relations.flange_reflector("hexapod-1")


def test_the_report_lists_a_calibration_only_when_it_was_used(store: Store) -> None:
    saved = store.save_calibration(
        "T_flange_reflector", CELL.robot.mounts["c2"].to_pose(), detail={"mount": "c2"}
    )
    relations = Relations(CELL, References(), store)
    relations.flange_reflector("c1")  # the c2 calibration does not apply on c1
    assert relations.used == []
    relations.flange_reflector("c2")
    assert [s.id for s in relations.used] == [saved.id]


def test_the_clamped_capto_is_the_docking_measurement_once_there_is_one(store: Store) -> None:
    relations = Relations(CELL, References(), store)
    chain = relations.chain("capto", "c2")
    nominal = (
        relations.flange_reflector("c2").pose.inv()
        @ CELL.robot.mounts["chuck"].to_pose()
        @ CELL.robot.chuck_capto.to_pose()
    )
    assert chain.T_reflector_P.isclose(nominal)
    measured = nominal @ Pose.from_rotvec([2e-4, 0.0, 0.0], [0.0, 1e-3, 0.0])
    store.save_calibration("T_c2_capto", measured)
    chain = relations.chain("capto", "c2")
    assert chain.T_reflector_P.isclose(measured)
    # T_flange_P goes through the reflector, so L and R describe the same point.
    assert chain.T_flange_P.isclose(relations.flange_reflector("c2").pose @ measured)
    bushing = relations.chain("bushing", "c2")
    assert bushing.T_reflector_P.isclose(measured @ CELL.drill.bushing.to_pose())


@pytest.mark.parametrize("point", ["flange", "c1", "c2", "capto", "bushing"])
def test_L_and_R_agree_when_every_relation_is_true(store: Store, point: str) -> None:
    relations = Relations(CELL, References(), store)
    chain = relations.chain(point, "c2")
    T_base_flange = Pose.from_quat([1.1, 0.1, 1.2], [0.0, 1.0, 0.0, 0.0])
    T_flange_reflector = relations.flange_reflector("c2").pose
    # The tracker's view of a perfectly calibrated cell, composed with pytransform3d.
    T_world_reflector = pt.concat(
        pt.concat(T_flange_reflector.matrix, T_base_flange.matrix), chain.T_world_base.matrix
    )
    L = chain.measured(Pose.from_matrix(T_world_reflector))
    R = chain.reported(T_base_flange)
    assert L.isclose(R, atol_m=1e-12, atol_rad=1e-12)
    assert chain.command(R).isclose(T_base_flange, atol_m=1e-12, atol_rad=1e-12)


def test_a_relative_motion_moves_P_in_its_own_frame() -> None:
    chain = PointChain(
        point="capto",
        mount="c2",
        T_world_base=random_pose(),
        T_reflector_P=random_pose(0.2),
        T_flange_P=random_pose(0.3),
    )
    T_base_flange = random_pose()
    motion = Pose.from_translation([0.0, 0.0, -0.05])
    before = chain.reported(T_base_flange)
    after = chain.reported(chain.moved(T_base_flange, motion))
    assert after.isclose(before @ motion, atol_m=1e-12, atol_rad=1e-12)
    assert_allclose(np.linalg.norm(after.position - before.position), 0.05, atol=1e-12)


def test_every_relation_a_calibration_measures_is_recorded_calibrated_or_nominal(
    store: Store,
) -> None:
    relations = Relations(CELL, References(), store)
    with relations.quiet():  # a calibration's start is not a use
        relations.chain("capto", "c2")
    assert relations.nominal == []
    relations.chain("capto", "c2")
    assert [r.name for r in relations.nominal] == [
        "T_c2_capto", "T_capto_reflector", "T_flange_reflector", "T_world_base"
    ]  # fmt: skip
    assert relations.nominal[0].source.startswith("nominal: T_flange_reflector⁻¹")
    saved = store.save_calibration("T_c2_capto", Pose.identity())
    fresh = Relations(CELL, References(), store)
    fresh.reflector_capto("c2")
    assert fresh.nominal == []
    assert [s.id for s in fresh.used] == [saved.id]


def test_a_bushing_calibration_holds_for_its_depth_and_mount_only(store: Store) -> None:
    relations = Relations(CELL, References(), store)
    need = Need("T_reflector_bushing", mount="c2", depth_m=3e-3)
    assert relations.missing(need) == f"no calibration of it in {store.path}"
    store.save_calibration(
        "T_reflector_bushing", Pose.identity(), detail={"mount": "c2", "depth_m": 5e-3}
    )
    why = relations.missing(need)
    assert why is not None
    assert "holes of 5 mm, this one is 3 mm deep" in why
    assert not relations.reflector_bushing("c2", 3e-3).calibrated
    assert (
        "nominal (calibration #1 does not apply" in relations.reflector_bushing("c2", 3e-3).source
    )
    assert relations.reflector_bushing("c2", 5e-3).calibrated
    assert relations.missing(Need("T_reflector_bushing", mount="c2", depth_m=5e-3)) is None
    assert relations.missing(Need("T_reflector_bushing", mount="c1", depth_m=5e-3)) is not None


def test_the_frames_capto_relation_is_calibrated_else_cads_inverted(store: Store) -> None:
    relations = Relations(CELL, References(), store)
    cad = PoseModel.from_pose(Pose.from_translation([0.1, 0.0, 0.0]))
    nominal = relations.capto_frame("frame-1", cad)
    assert nominal is not None
    assert nominal.pose.isclose(Pose.from_translation([-0.1, 0.0, 0.0]))
    assert not nominal.calibrated
    measured = Pose.from_translation([0.05, -0.08, -0.02])
    store.save_calibration("T_capto_frame", measured, detail={"frame": "frame-1"})
    calibrated = relations.capto_frame("frame-1", cad)
    assert calibrated is not None
    assert calibrated.calibrated
    assert calibrated.pose.isclose(measured)
