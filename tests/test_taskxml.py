"""cell.taskxml: the shipped task files, units, defaults, lines, and every refusal with its line."""

from __future__ import annotations

import hashlib
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from lxml import etree
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell import taskxml
from cell.celldesc import load_cell
from cell.compensation import LoopConfig
from cell.geometry import Pose
from cell.kinematics import JointLimitError
from cell.reachability import default_inverse_kinematics
from cell.tasks import (
    CORE_TASKS,
    AdjustTask,
    CalibrateTask,
    DockTask,
    DrillTask,
    Environment,
    LockTask,
    MessageTask,
    ProbeTask,
    TaskRegistry,
    UndockTask,
    UnlockTask,
    VerifyTask,
)
from cell.tasks.fields import repeated_of, xml_name

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "tasks").glob("*.xml"))
INVALID = ROOT / "tests" / "data" / "invalid"
NS = "urn:cell:tasks:1"


def environment(**changes: object) -> Environment:
    return Environment(load_cell(), **changes)  # type: ignore[arg-type]


def write(tmp_path: Path, body: str, name: str = "t.xml", root: str = "") -> Path:
    path = tmp_path / name
    path.write_text(
        f'<?xml version="1.0"?>\n<tasks xmlns="{NS}" version="1"{root}>\n'
        + textwrap.dedent(body).strip("\n")
        + "\n</tasks>\n",
        encoding="utf-8",
    )
    return path


def errors(path: Path, **env: object) -> list[str]:
    result = taskxml.validate(path, environment=environment(**env))
    return [str(p) for p in result.errors]


HEXAPOD_REFERENCE = """
  <references>
    <location id="hexapod-1.ref" module="hexapod-1">
      <position x="4003" y="352.5" z="-288"/><quaternion q0="0" q1="0" q2="0" q3="1"/>
    </location>
  </references>
"""


# -- the shipped files ---------------------------------------------------------------------
def test_every_shipped_task_file_is_valid() -> None:
    assert {p.name for p in SHIPPED} >= {
        "hexapod.xml",
        "drill.xml",
        "calibrate.xml",
        "full-cell.xml",
    }
    for path in SHIPPED:
        result = taskxml.validate(path, environment=environment())
        assert result.errors == [], path
        assert result.sequence is not None


def test_hexapod_file_follows_the_thesis_dock_and_adjust_sequence() -> None:
    sequence = taskxml.load(ROOT / "tasks" / "hexapod.xml", environment=environment())
    motions = [type(t) for t in sequence.tasks if not isinstance(t, MessageTask)]
    # thesis fig. 8.6: probe, dock, docked + unlocked, move/adjust, locked + released; then
    # the released module is verified
    assert motions == [
        ProbeTask, DockTask, UnlockTask, AdjustTask, LockTask, UndockTask, VerifyTask
    ]  # fmt: skip
    adjust = next(t for t in sequence.tasks if isinstance(t, AdjustTask))
    # inside the ±50 µm / ±0.0005 rad the verification accepts
    assert adjust.position_tolerance_m == pytest.approx(30e-6)
    assert adjust.rotation_tolerance_rad == pytest.approx(3e-4)
    assert adjust.timeout_s == 20.0
    reflector = [a.body for t in sequence.tasks if isinstance(t, MessageTask) for a in t.simulate]
    assert reflector == ["hexapod-1", "c2", "hexapod-1"]


def test_full_cell_calibrates_reconfigures_both_modules_and_drills() -> None:
    sequence = taskxml.load(ROOT / "tasks" / "full-cell.xml", environment=environment())
    assert isinstance(sequence.tasks[1], CalibrateTask)
    docked = [t.module for t in sequence.tasks if isinstance(t, DockTask)]
    assert docked == ["hexapod-1", "pogo-1"]
    assert [t.hole for t in sequence.tasks if isinstance(t, DrillTask)] == ["h1", "h2"]


def test_sequence_records_source_hash_units_and_lines() -> None:
    path = ROOT / "tasks" / "hexapod.xml"
    sequence = taskxml.load(path, environment=environment())
    assert sequence.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert (sequence.length_unit, sequence.angle_unit) == ("mm", "rad")
    tags = re.compile(r"^\s*<(message|probe|dock|unlock|adjust|lock|undock|verify)[\s>/]")
    text = path.read_text(encoding="utf-8").splitlines()
    lines = [number for number, line in enumerate(text, start=1) if tags.match(line)]
    assert [t.sourceline for t in sequence.tasks] == lines  # the start tag's line
    assert sequence.where(sequence.tasks[0]) == f"{path}:{lines[0]}"


# -- units and defaults --------------------------------------------------------------------
def _calibrate_file(tmp_path: Path, unit: str, name: str) -> Path:
    length, angle = unit.split("/")
    k = 1.0 if length == "m" else 1000.0
    a = 1.0 if angle == "rad" else 180.0 / math.pi
    return write(
        tmp_path,
        f"""
        <references>
          <location id="c">
            <position x="{3.9 * k!r}" y="{0.1 * k!r}" z="{1.2 * k!r}"/>
            <euler-zyx alpha="{0.3 * a!r}" beta="{-0.2 * a!r}" gamma="{1.1 * a!r}"/>
          </location>
        </references>
        <sequence>
          <calibrate around="c" spread="{0.25 * k!r}" tilt="{0.3 * a!r}"/>
          <move to="c" compensated="true" speed="{0.2 * k!r}"
                position-tolerance="{4e-5 * k!r}" rotation-tolerance="{2e-4 * a!r}"/>
        </sequence>
        """,
        name=name,
        root=f' length-unit="{length}" angle-unit="{angle}"',
    )


def test_units_are_converted_once_to_si() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        loaded = {
            unit: taskxml.load(
                _calibrate_file(Path(folder), unit, unit.replace("/", "-")),
                environment=environment(),
            )
            for unit in ("m/rad", "mm/deg", "mm/rad", "m/deg")
        }
    for unit, sequence in loaded.items():
        location = sequence.references.locations[0].pose.to_pose()
        assert_allclose(location.position, [3.9, 0.1, 1.2], atol=1e-12, err_msg=unit)
        oracle = Rotation.from_euler("ZYX", [0.3, -0.2, 1.1])  # thesis eq. 3.4, independent
        assert (oracle.inv() * location.rotation).magnitude() < 1e-9, unit
        calibrate, move = sequence.tasks
        assert calibrate.spread_m == pytest.approx(0.25)
        assert calibrate.tilt_rad == pytest.approx(0.3)
        assert move.speed_mps == pytest.approx(0.2)
        assert move.position_tolerance_m == pytest.approx(4e-5)
        assert move.rotation_tolerance_rad == pytest.approx(2e-4)


def test_defaults_are_the_thesis_values(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        HEXAPOD_REFERENCE
        + """
        <sequence>
          <probe target="hexapod-1" save-as="found"/>
          <dock module="hexapod-1" at="found"/>
          <unlock module="hexapod-1"/>
          <adjust module="hexapod-1" to="hexapod-1.ref"/>
          <lock module="hexapod-1"/>
          <undock module="hexapod-1"/>
        </sequence>
        """,
    )
    adjust = taskxml.load(path, environment=environment()).tasks[3]
    assert isinstance(adjust, AdjustTask)
    assert adjust.position_tolerance_m == 5e-5  # thesis 4.6: a_p = 0.05 mm
    assert adjust.rotation_tolerance_rad == 5e-4  # thesis 4.6: a_r = 0.0005 rad
    assert adjust.gain == 1.0  # thesis 4.5.1
    assert adjust.timeout_s == 10.0  # thesis 8.2: within 10 s
    assert adjust.max_step_position_m == 2e-3
    assert adjust.point == "capto"
    assert adjust.loop_config() == LoopConfig()  # the loop's own defaults, not a second set


def test_loop_settings_reach_the_compensation_loop(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        HEXAPOD_REFERENCE
        + """
        <sequence>
          <move to="hexapod-1.ref" compensated="true" gain="0.8" max-iterations="7"
                position-tolerance="0.03" rotation-tolerance="0.0002" timeout="5"
                max-step-position="1" max-step-rotation="0.005"/>
        </sequence>
        """,
    )
    [move] = taskxml.load(path, environment=environment()).tasks
    assert move.loop_config() == LoopConfig(  # type: ignore[attr-defined]
        gain=0.8,
        max_iterations=7,
        position_tolerance_m=3e-5,
        rotation_tolerance_rad=2e-4,
        timeout_s=5.0,
        max_step_position_m=1e-3,
        max_step_rotation_rad=0.005,
    )


def test_quaternion_and_euler_give_the_same_pose(tmp_path: Path) -> None:
    q = Rotation.from_euler("ZYX", [0.2, 0.1, -0.3]).as_quat(scalar_first=True)
    path = write(
        tmp_path,
        f"""
        <references>
          <location id="a"><position x="1" y="2" z="3"/>
            <quaternion q0="{q[0]:.17g}" q1="{q[1]:.17g}"
                        q2="{q[2]:.17g}" q3="{q[3]:.17g}"/></location>
          <location id="b"><position x="1" y="2" z="3"/>
            <euler-zyx alpha="0.2" beta="0.1" gamma="-0.3"/></location>
          <location id="c"><position x="1" y="2" z="3"/></location>
        </references>
        <sequence><move to="a"/><move to="b"/><move to="c"/></sequence>
        """,
    )
    locations = taskxml.load(path, environment=environment()).references.locations
    a, b, c = (loc.pose.to_pose() for loc in locations)
    assert a.isclose(b, atol_m=1e-12, atol_rad=1e-9)
    assert_allclose(c.quat, [1, 0, 0, 0])
    assert_allclose(a.position, [1e-3, 2e-3, 3e-3])


# -- the XSD and the models agree -----------------------------------------------------------
def test_schema_and_task_models_name_the_same_attributes_and_children() -> None:
    xs = "{http://www.w3.org/2001/XMLSchema}"
    schema = etree.fromstring(taskxml.schema_text().encode())

    def names(type_name: str) -> set[str]:
        node = schema.find(f"{xs}complexType[@name='{type_name}']")
        assert node is not None, type_name
        found = {a.get("name", "") for a in node.iter(f"{xs}attribute")}
        found |= {e.get("name", "") for e in node.iter(f"{xs}element")}
        for group in node.iter(f"{xs}attributeGroup"):
            ref = group.get("ref", "").split(":")[-1]
            group_node = schema.find(f"{xs}attributeGroup[@name='{ref}']")
            found |= {a.get("name", "") for a in group_node.iter(f"{xs}attribute")}
        if node.find(f"{xs}group") is not None or node.find(f"{xs}sequence/{xs}group") is not None:
            found.add("pose")
        base = node.find(f".//{xs}extension")
        if base is not None:
            found |= names(base.get("base", "").split(":")[-1])
        return found

    sequence = schema.find(f"{xs}complexType[@name='Sequence']")
    elements = {
        e.get("name"): e.get("type", "").split(":")[-1] for e in sequence.iter(f"{xs}element")
    }
    assert set(elements) == {m.ELEMENT for m in CORE_TASKS}
    for model in CORE_TASKS:
        fields = {
            repeated_of(f) or xml_name(n, f)
            for n, f in model.model_fields.items()
            if n != "sourceline"
        }
        assert names(elements[model.ELEMENT]) == fields, model.ELEMENT


# -- refusals: every problem with its line ----------------------------------------------
INVALID_CASES = [
    ("malformed.xml", [(6, "not well-formed XML: Opening and ending tag mismatch: probe line 4")]),
    (
        "schema.xml",
        [
            (9, "<probe> attribute windw: not allowed; did you mean 'window'?"),
            (10, "<dock> attribute standoff: '-50' must be greater than 0"),
            (12, "<adjust> attribute position-tolerance: 'INF' is not a finite decimal number"),
        ],
    ),
    (
        "unknown-reference.xml",
        [
            (
                12,
                "adjust 'adjust-hexapod' refers to location 'hexapod-2.ref' (to=), which is not "
                "defined in <references> nor saved by an earlier probe; defined: hexapod-1.ref",
            ),
        ],
    ),
    (
        "unknown-module.xml",
        [
            (
                4,
                "probe refers to module or drill frame 'hexapod-9' (target=), which is not in cell "
                "'lab'; known: hexapod-1, pogo-1, frame-1",
            ),
            (5, "dock refers to module 'hexapod-9' (module=), which is not in cell 'lab'"),
        ],
    ),
    ("bad-units.xml", [(2, "<tasks> attribute length-unit: 'inch' is not one of 'mm', 'm'")]),
    ("gain.xml", [(12, "<adjust> attribute gain: '2.5' must be less than 2 (the loop is stable")]),
    (
        "duplicate-ids.xml",
        [
            (5, "duplicate location 'centre' (first at line 4)"),
            (9, "duplicate task id 'go' (first at line 8)"),
        ],
    ),
    ("entity.xml", [(2, "a <!DOCTYPE> is not allowed in a task file")]),
    ("external-dtd.xml", [(3, "a <!DOCTYPE> is not allowed in a task file")]),
    ("version.xml", [(2, "the file is task format 2")]),
    ("quaternion.xml", [(6, "<quaternion> [1.0, 0.1, 0.0, 0.0] is not a unit quaternion")]),
    (
        "module-order.xml",
        [
            (9, "unlock: 'pogo-1' is not docked"),
            (12, "adjust moves module 'hexapod-1', which is docked but locked (line 11)"),
            (13, "lock: 'hexapod-1' is already locked (line 11)"),
            (15, "undock: 'hexapod-1' is still unlocked (line 14)"),
            (15, "the sequence ends with module 'hexapod-1' unlocked (line 14)"),
        ],
    ),
]


@pytest.mark.parametrize(("name", "expected"), INVALID_CASES, ids=[c[0] for c in INVALID_CASES])
def test_invalid_files_report_every_error_at_its_line(
    name: str, expected: list[tuple[int, str]]
) -> None:
    path = INVALID / name
    found = errors(path)
    assert len(found) == len(expected), found
    for message, (line, text) in zip(found, expected, strict=True):
        assert message.startswith(f"{path}:{line}: "), message
        assert text in message, message


def test_entity_expansion_is_refused_without_expanding(tmp_path: Path) -> None:
    """The byte scan refuses the DTD before the parser sees it, even in UTF-16."""
    text = (INVALID / "entity.xml").read_text(encoding="utf-8")
    utf16 = tmp_path / "entity-utf16.xml"
    utf16.write_bytes(text.replace('encoding="UTF-8"', 'encoding="UTF-16"').encode("utf-16"))
    [problem] = errors(utf16)
    assert "a <!DOCTYPE> is not allowed" in problem


def test_missing_file_is_an_error_naming_it(tmp_path: Path) -> None:
    [problem] = errors(tmp_path / "nope.xml")
    assert problem.startswith(f"{tmp_path / 'nope.xml'}: cannot read the task file")


def test_root_without_namespace_or_version(tmp_path: Path) -> None:
    bare = tmp_path / "bare.xml"
    bare.write_text('<tasks version="1"><sequence/></tasks>')
    assert errors(bare) == [
        f'{bare}:1: the root <tasks> has no namespace; a task file has <tasks xmlns="{NS}" '
        'version="1">'
    ]
    unversioned = tmp_path / "unversioned.xml"
    unversioned.write_text(f'<tasks xmlns="{NS}"><sequence/></tasks>')
    assert "has no version" in errors(unversioned)[0]


def test_reference_defined_later_by_a_probe_is_an_ordering_error(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        <sequence>
          <dock module="hexapod-1" at="found"/>
          <probe target="hexapod-1" save-as="found"/>
        </sequence>
        """,
    )
    [problem, *_] = errors(path)
    assert problem.startswith(
        f"{path}:4: dock refers to location 'found' (at=), which is saved "
        "only by the probe at line 5, after this task"
    )


def test_reflector_and_tool_positions_are_checked(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        <references>
          <drill-frame id="frame-1"><position x="3.7" y="0" z="0.8"/>
            <hole id="h1" diameter="6" depth="3"><position x="40" y="40" z="0"/></hole>
          </drill-frame>
        </references>
        <sequence>
          <message><text>reflector on c2</text>
            <simulate action="mount-reflector" body="c2"/></message>
          <probe target="hexapod-1" save-as="found"/>
          <message><text>empty the chuck</text><simulate action="unmount-tool"/></message>
          <drill frame="frame-1" hole="h1"/>
          <drill frame="frame-1" hole="h9"/>
        </sequence>
        """,
    )
    found = errors(path)
    assert found[0].startswith(
        f"{path}:11: probe needs the reflector on hexapod-1, but line 10 put it on c2"
    )
    assert found[1].startswith(
        f"{path}:13: drill controls the drill bushing, but line 12 emptied the chuck"
    )
    assert f"{path}:14: drill drills hole 'h9', which is not in <drill-frame" in found[-1]
    assert "holes: h1" in found[-1]


def test_many_errors_in_one_file_are_all_reported(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        <sequence>
          <adjust to="nowhere" gain="3"/>
          <probe target="hexapod-7" save-as="x"/>
          <lock module="pogo-9"/>
          <move to="elsewhere" id="m"/>
        </sequence>
        """,
    )
    lines = [int(p.split(":")[1]) for p in errors(path)]
    assert lines == [4, 5, 6, 7]


# -- the environment: the store's knowledge and reach ---------------------------------------
def test_locations_stored_by_earlier_runs_are_known(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        '<sequence><dock module="hexapod-1" at="hexapod-1.as-found"/>'
        '<undock module="hexapod-1"/></sequence>',
    )
    assert "hexapod-1.as-found" in errors(path)[0]
    stored = {"hexapod-1.as-found": Pose.from_quat([4.0, 0.35, -0.3], [0, 0, 0, 1])}
    assert errors(path, locations=stored) == []


class RecordingArm:
    """A stand-in for `cell.kinematics`: reach is a sphere of 1.95 m about the base."""

    def __init__(self) -> None:
        self.targets: list[Pose] = []

    def __call__(self, T_base_flange: Pose) -> np.ndarray:
        self.targets.append(T_base_flange)
        distance = float(np.linalg.norm(T_base_flange.position))
        if distance > 1.95:
            raise ValueError(f"target {distance:.3f} m from axis 1, beyond the 1.950 m reach")
        return np.zeros(6)


def test_reach_is_checked_through_base_and_tool_offsets(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        <references>
          <location id="near"><position x="3900" y="0" z="1200"/></location>
          <location id="far"><position x="1000" y="0" z="1200"/></location>
          <offset from="flange" to="c2"><position x="0" y="-125" z="95"/>
            <euler-zyx alpha="0" beta="0" gamma="-1.5707963267948966"/></offset>
        </references>
        <sequence>
          <move to="near" point="c2"/>
          <move id="too-far" to="far" point="c2"/>
        </sequence>
        """,
    )
    arm = RecordingArm()
    T_world_base = Pose.from_euler_zyx([5.3, 0.0, 0.0], math.pi, 0.0, 0.0)
    found = errors(
        path, T_world_base=T_world_base, T_world_base_source="test", inverse_kinematics=arm
    )
    assert len(found) == 1
    assert found[0].startswith(
        f"{path}:11: move 'too-far': the target for c2, at (1000.0, 0.0, 1200.0 mm) in world, "
        "is out of the robot's reach: target"
    )
    assert "T_world_base from test" in found[0]
    # the independent composition: T_base_flange = T_world_base⁻¹ · B · T_flange_c2⁻¹
    B = np.eye(4)
    B[:3, 3] = [3.9, 0.0, 1.2]
    T_flange_c2 = np.eye(4)
    T_flange_c2[:3, :3] = Rotation.from_euler("x", -math.pi / 2).as_matrix()
    T_flange_c2[:3, 3] = [0.0, -0.125, 0.095]
    expected = np.linalg.inv(T_world_base.matrix) @ B @ np.linalg.inv(T_flange_c2)
    assert_allclose(arm.targets[0].matrix, expected, atol=1e-12)


@pytest.mark.parametrize(
    ("root", "far", "at", "wrist"),
    [
        (' length-unit="mm"', 'x="1000" y="0" z="1200"', "(1000.0, 0.0, 1200.0 mm)", " mm from"),
        (' length-unit="m"', 'x="1" y="0" z="1.2"', "(1.0000, 0.0000, 1.2000 m)", " m from"),
    ],
)
def test_a_reach_error_speaks_in_the_file_s_units(
    tmp_path: Path, root: str, far: str, at: str, wrist: str
) -> None:
    path = write(
        tmp_path,
        f"""
        <references><location id="far"><position {far}/></location></references>
        <sequence><move id="too-far" to="far" point="c2"/></sequence>
        """,
        root=root,
    )
    [found] = errors(
        path,
        T_world_base=Pose.from_euler_zyx([5.3, 0.0, 0.0], math.pi, 0.0, 0.0),
        T_world_base_source="test",
        inverse_kinematics=default_inverse_kinematics(),
    )
    assert f"the target for c2, at {at} in world, is out of the robot's reach" in found
    assert "the wrist centre would be " in found
    assert wrist in found
    assert "Pose(" not in found


def test_a_joint_limit_error_speaks_in_the_file_s_angle_unit(tmp_path: Path) -> None:
    def beyond_axis_5(T_base_flange: Pose) -> np.ndarray:
        raise JointLimitError(
            "IRB4400: axis 5 would be at 131.8°",
            axis=5,
            value_rad=2.3,
            limit_rad=2.0944,
            range_rad=(-2.0944, 2.0944),
        )

    path = write(
        tmp_path,
        """
        <references><location id="far"><position x="1" y="0" z="1.2"/></location></references>
        <sequence><move to="far" point="c2"/></sequence>
        """,
        root=' length-unit="m" angle-unit="deg"',
    )
    [found] = errors(path, T_world_base=Pose.identity(), inverse_kinematics=beyond_axis_5)
    assert (
        "axis 5 would be at 131.78°, above its upper limit 120.00° (range -120.00° to 120.00°)"
        in found
    )


def test_calibrations_in_the_store_take_precedence_over_file_offsets(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        <references>
          <location id="near"><position x="3900" y="0" z="1200"/></location>
          <offset from="flange" to="c2"><position x="0" y="0" z="100"/></offset>
        </references>
        <sequence><move to="near" point="c2"/></sequence>
        """,
    )
    arm = RecordingArm()
    calibrated = Pose.from_translation([0.0, 0.0, 0.2])
    errors(
        path,
        T_world_base=Pose.identity(),
        offsets={"T_flange_c2": calibrated},
        inverse_kinematics=arm,
    )
    assert_allclose(arm.targets[0].position, [3.9, 0.0, 1.0])


def test_reach_unknown_is_a_warning_not_silence(tmp_path: Path) -> None:
    path = write(tmp_path, HEXAPOD_REFERENCE + '<sequence><move to="hexapod-1.ref"/></sequence>')
    no_arm = taskxml.validate(path, environment=environment())
    assert [p.message for p in no_arm.warnings] == [
        "reach and joint limits not checked: no inverse kinematics available"
    ]
    no_base = taskxml.validate(path, environment=environment(inverse_kinematics=RecordingArm()))
    assert "T_world_base is unknown" in no_base.warnings[0].message


def test_registry_has_every_core_task() -> None:
    registry = TaskRegistry.core()
    assert {t.model for t in registry} == set(CORE_TASKS)
    assert all(t.model.NAMESPACE == NS for t in registry)
