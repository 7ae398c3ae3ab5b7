"""cell.tasks.checks: the plant state a sequence walks through, on sequences built in Python."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.celldesc import load_cell
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.tasks import (
    AdjustTask,
    CalibrateTask,
    DockTask,
    DrillTask,
    Environment,
    Location,
    LockTask,
    MessageTask,
    MoveTask,
    ProbeTask,
    References,
    SimAction,
    TaskModel,
    TaskSequence,
    UndockTask,
    UnlockTask,
    check_sequence,
)

HERE = PoseModel(position_m=(3.9, -0.6, 0.7))
HEXAPOD_1 = load_cell().module("hexapod-1").capto  # where the default cell installs them
POGO_1 = load_cell().module("pogo-1").capto
REFERENCES = References(
    locations=(
        Location(id="hexapod-1.ref", module="hexapod-1", pose=HEXAPOD_1, sourceline=3),
        Location(id="pogo-1.ref", module="pogo-1", pose=POGO_1, sourceline=4),
        Location(id="spot", pose=HERE, sourceline=5),
    )
)


def check(*tasks: TaskModel) -> list[tuple[int, str, str]]:
    numbered = tuple(t.model_copy(update={"sourceline": 10 + i}) for i, t in enumerate(tasks))
    sequence = TaskSequence(
        source=Path("s.xml"), sha256="0" * 64, references=REFERENCES, tasks=numbered
    )
    return [(p.line, p.severity, p.message) for p in check_sequence(sequence, REACHES_ALL)]


# an arm that reaches everything, so that only the plant state is under test
REACHES_ALL = Environment(
    load_cell(),
    T_world_base=Pose.identity(),
    offsets={
        name: Pose.identity()
        for name in (
            "T_flange_c1",
            "T_flange_c2",
            "T_flange_chuck",
            "T_chuck_capto",
            "T_capto_bushing",
        )
    },
    inverse_kinematics=lambda T_base_flange: None,
)


def reflector(body: str) -> MessageTask:
    return MessageTask(
        text=f"reflector on {body}", simulate=(SimAction(action="mount-reflector", body=body),)
    )


def tool(action: str) -> MessageTask:
    sim = SimAction(action=action, tool="drill" if action == "mount-tool" else None)  # type: ignore[arg-type]
    return MessageTask(text=action, simulate=(sim,))


DOCK = DockTask(module="hexapod-1", at="hexapod-1.ref")
RECONFIGURE = (
    DOCK,
    UnlockTask(module="hexapod-1"),
    AdjustTask(module="hexapod-1", to="hexapod-1.ref"),
    LockTask(module="hexapod-1"),
    UndockTask(module="hexapod-1"),
)


def test_a_correct_reconfiguration_has_no_problem() -> None:
    assert check(reflector("c2"), *RECONFIGURE) == []


def test_docking_an_occupied_chuck_is_refused() -> None:
    [(line, _, message), *_] = check(DOCK, DockTask(module="pogo-1", at="pogo-1.ref"))
    assert line == 11
    assert message == (
        "dock docks 'pogo-1', but the chuck holds 'hexapod-1' (line 10): undock it first"
    )


def test_docking_with_the_drill_in_the_chuck_is_refused() -> None:
    [(line, _, message), *_] = check(tool("mount-tool"), DOCK)
    assert line == 11
    assert "line 10 put the drill in the chuck" in message


def test_a_location_of_another_module_is_refused() -> None:
    problems = check(DockTask(module="hexapod-1", at="pogo-1.ref"))
    assert problems[0][2].startswith(
        "dock uses 'pogo-1.ref' for module 'hexapod-1', but the <location> at line 4 makes it "
        "the location of 'pogo-1'"
    )


def test_moving_against_a_docked_module() -> None:
    locked = check(DOCK, AdjustTask(to="spot"), UndockTask(module="hexapod-1"))
    assert locked[0][:2] == (11, "error")
    assert "holds module 'hexapod-1', docked (line 10): unlock it to move it" in locked[0][2]
    unlocked = check(DOCK, UnlockTask(module="hexapod-1"), AdjustTask(to="spot"), *RECONFIGURE[3:])
    assert 'use <adjust module="hexapod-1">' in unlocked[0][2]
    carried = check(DOCK, UnlockTask(module="hexapod-1"), MoveTask(to="spot"), *RECONFIGURE[3:])
    assert carried == []  # a plain move carries an unlocked module
    assert (
        "calibrate moves the robot"
        in check(DOCK, CalibrateTask(around="spot"), UndockTask(module="hexapod-1"))[0][2]
    )


def test_drilling_needs_the_drill_and_no_module() -> None:
    problems = check(DOCK, DrillTask(frame="frame-1", hole="h1"), UndockTask(module="hexapod-1"))
    assert any(
        "controls the drill bushing, but the chuck holds module 'hexapod-1'" in p[2]
        for p in problems
    )


def test_probing_and_measuring_need_the_reflector_in_the_right_place() -> None:
    problems = check(
        reflector("hexapod-1"),
        DOCK,
        UndockTask(module="hexapod-1"),
        reflector("c2"),
        ProbeTask(target="pogo-1", save_as="p"),
    )
    assert problems[0][:2] == (11, "error")
    assert "dock measures the robot, but line 10 put the reflector on hexapod-1" in problems[0][2]
    assert problems[1][0] == 14
    assert "probe needs the reflector on pogo-1, but line 13 put it on c2" in problems[1][2]


def test_a_module_left_docked_is_a_warning_and_left_unlocked_an_error() -> None:
    assert check(DOCK) == [
        (10, "warning", "the sequence ends with module 'hexapod-1' docked (line 10)")
    ]
    [(line, severity, message)] = check(DOCK, UnlockTask(module="hexapod-1"))
    assert (line, severity) == (11, "error")
    assert message.startswith("the sequence ends with module 'hexapod-1' unlocked (line 11)")


def test_adjusting_a_module_controls_its_capto() -> None:
    problems = check(
        DOCK,
        UnlockTask(module="hexapod-1"),
        AdjustTask(module="hexapod-1", to="hexapod-1.ref", point="c2"),
        *RECONFIGURE[3:],
    )
    assert 'use point="capto"' in problems[0][2]


def test_rest_rounds_need_a_module_to_rest() -> None:
    [(line, severity, message)] = check(AdjustTask(to="spot", rest_rounds=2))
    assert (line, severity) == (10, "error")
    assert "rest-rounds lets a module rest under soft servo" in message
    assert check(
        DOCK, UnlockTask(module="hexapod-1"),
        AdjustTask(module="hexapod-1", to="hexapod-1.ref", rest_rounds=2), *RECONFIGURE[3:],
    ) == []  # fmt: skip


@pytest.mark.parametrize(
    ("action", "needs"),
    [
        (SimAction(action="mount-reflector"), "mount-reflector needs body="),
        (SimAction(action="mount-tool"), 'mount-tool needs tool="drill"'),
    ],
)
def test_simulation_actions_need_their_argument(action: SimAction, needs: str) -> None:
    [(_, _, message)] = check(MessageTask(text="x", simulate=(action,)))
    assert message.startswith(needs)


def test_move_needs_exactly_one_target() -> None:
    [(_, _, message)] = check(MoveTask())
    assert message == 'move has neither to="..." and an inline <position>: give exactly one of them'
    [(_, _, message)] = check(MoveTask(to="spot", pose=HERE))
    assert message.startswith('move has both to="..." and an inline <position>')


def test_uncompensated_move_with_loop_settings_warns() -> None:
    [(_, severity, message)] = check(MoveTask(to="spot", gain=0.5))
    assert severity == "warning"
    assert message.startswith("gain apply only to a compensated move")
