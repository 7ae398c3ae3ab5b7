"""A program for the robot's own controller: KUKA KRL and ABB RAPID (seed 002, 3.3.4).

The seed's post-processor edits the ISO program it corrected, keeping its header, feed and
end. These write the program as the robot language runs it: the controlled point's poses
in the robot's base frame (T_base_P = T_world_base⁻¹ · T_world_P, mm), the tool as tool
data (T_flange_P), a fine move to the first point, the pause, then linear moves at the
feed with a 1 mm blend (KRL ``C_DIS``, RAPID ``z1``) to a fine last point. KRL orientation
is A, B, C in degrees, R = Rz(A)·Ry(B)·Rx(C); RAPID's is the scalar-first quaternion and
runs with ``ConfL \\Off``, as the thesis's programs do. Pure text out.
"""

from __future__ import annotations

import re

from scipy.spatial.transform import Rotation

from cell.correction.program import Program
from cell.geometry import Pose

__all__ = ["to_krl", "to_rapid"]

BLEND_M = 0.001


def _name(name: str) -> str:
    """A robot-language identifier from a task id: letters, digits, underscores."""
    clean = re.sub(r"[^A-Za-z0-9_]", "_", name) or "path"
    return clean if clean[0].isalpha() else f"p_{clean}"


def _base_poses(program: Program, T_world_base: Pose) -> list[Pose]:
    T_base_world = T_world_base.inv()
    rotations = program.rotations
    poses = []
    for k, p in enumerate(program.positions_m):
        R = rotations[k] if rotations is not None else Rotation.identity().as_matrix()
        world = Pose.from_quat(p, Rotation.from_matrix(R).as_quat(scalar_first=True))
        poses.append(T_base_world @ world)
    return poses


def _krl_frame(pose: Pose) -> str:
    x, y, z = (1e3 * v for v in pose.position)
    a, b, c = Rotation.from_matrix(pose.rotation_matrix).as_euler("ZYX", degrees=True)
    return f"{{X {x:.3f},Y {y:.3f},Z {z:.3f},A {a:.4f},B {b:.4f},C {c:.4f}}}"


def to_krl(
    program: Program,
    T_world_base: Pose,
    T_flange_tool: Pose,
    name: str,
    pause_s: float = 2.0,
    comment: str = "",
) -> str:
    """A KRL ``.src`` with the program's points as LIN moves at the feed (m/s)."""
    ident = _name(name)
    poses = _base_poses(program, T_world_base)
    lines = [
        f"DEF {ident}()",
        f"; {comment}" if comment else f"; {program.n_points} points, written by cell correct",
        f"$TOOL = {_krl_frame(T_flange_tool)}",
        "$BASE = $NULLFRAME",
        f"$VEL.CP = {program.speed_mps:.6f}",
        f"$APO.CDIS = {BLEND_M * 1e3:g}",
        f"LIN {_krl_frame(poses[0])}",
        f"WAIT SEC {pause_s:g}  ; the pause the measurement synchronises on",
    ]
    for pose in poses[1:-1]:
        lines.append(f"LIN {_krl_frame(pose)} C_DIS")
    lines.append(f"LIN {_krl_frame(poses[-1])}")
    lines += ["END", ""]
    return "\n".join(lines)


def _rapid_pose(pose: Pose) -> str:
    x, y, z = (1e3 * v for v in pose.position)
    q = pose.quat
    return f"[[{x:.3f},{y:.3f},{z:.3f}],[{q[0]:.7f},{q[1]:.7f},{q[2]:.7f},{q[3]:.7f}]"


def to_rapid(
    program: Program,
    T_world_base: Pose,
    T_flange_tool: Pose,
    name: str,
    pause_s: float = 2.0,
    tool_mass_kg: float = 0.0,
    comment: str = "",
) -> str:
    """A RAPID module with the program's points as robtargets and MoveL at the feed."""
    ident = _name(name)
    poses = _base_poses(program, T_world_base)
    unconfigured = ",[0,0,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]]"
    feed = program.speed_mps * 1e3
    lines = [
        f"MODULE {ident}_mod",
        f"  ! {comment}" if comment else f"  ! {program.n_points} points, written by cell correct",
        f"  PERS tooldata tPath := [TRUE,{_rapid_pose(T_flange_tool)}],"
        f"[{max(tool_mass_kg, 0.001):g},[0,0,0],[1,0,0,0],0,0,0]];",
        f"  CONST speeddata vFeed := [{feed:.3f},500,5000,1000];",
    ]
    for k, pose in enumerate(poses):
        lines.append(f"  CONST robtarget p{k + 1} := {_rapid_pose(pose)}{unconfigured};")
    lines += [
        f"  PROC {ident}()",
        "    ConfL \\Off;",
        "    MoveL p1, v100, fine, tPath;",
        f"    WaitTime {pause_s:g};  ! the pause the measurement synchronises on",
    ]
    for k in range(2, len(poses)):
        lines.append(f"    MoveL p{k}, vFeed, z{BLEND_M * 1e3:g}, tPath;")
    lines.append(f"    MoveL p{len(poses)}, vFeed, fine, tPath;")
    lines += ["  ENDPROC", "ENDMODULE", ""]
    return "\n".join(lines)
