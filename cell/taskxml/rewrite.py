"""A task file with one path's points replaced: the corrected program, as the seed's
post-processor edits the NC program and keeps the rest (seed 002, 3.3.4).

Text in, text out: every other element, comment and attribute stays as written; the
``<polyline>`` named gets the new ``<waypoint>`` elements (in the file's length unit), the
points it was corrected for as ``<target>`` elements, and its ``correction-pass``.
"""

from __future__ import annotations

from collections.abc import Sequence

from lxml import etree

from cell.geometry import Pose
from cell.tasks.checks import Problem
from cell.tasks.model import CORE_NAMESPACE
from cell.taskxml.reader import TaskFileError

__all__ = ["replace_path"]

_SCALE = {"mm": 1e3, "m": 1.0}


def replace_path(
    xml: bytes,
    task_id: str,
    points: Sequence[Pose],
    targets: Sequence[Pose],
    correction_pass: int,
    source: str = "the task file",
) -> bytes:
    """``xml`` with the ``<polyline id="task_id">``'s points and targets replaced."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_blank_text=False)
    try:
        root = etree.fromstring(xml, parser)
    except etree.XMLSyntaxError as exc:
        raise _error(source, f"not well-formed XML: {exc.msg}", exc.lineno or 0) from exc
    ns = f"{{{CORE_NAMESPACE}}}"
    found = [e for e in root.iter(f"{ns}polyline") if e.get("id") == task_id]
    if len(found) != 1:
        ids = [e.get("id") or "(no id)" for e in root.iter(f"{ns}polyline")]
        raise _error(
            source,
            f"{len(found)} <polyline id={task_id!r}>; polylines: {', '.join(ids) or 'none'}",
        )
    if len(points) != len(targets):
        raise ValueError("a corrected path keeps one target per point")
    element = found[0]
    unit = root.get("length-unit", "mm")
    scale = _SCALE.get(unit)
    if scale is None:
        raise _error(source, f"length-unit {unit!r} is neither mm nor m", root.sourceline or 0)
    old = [
        c for c in element if isinstance(c.tag, str) and c.tag in (f"{ns}waypoint", f"{ns}target")
    ]
    indent = _indent(element)
    for child in old:
        element.remove(child)
    element.text = "\n" + indent + "  "
    children = [(f"{ns}waypoint", p) for p in points] + [(f"{ns}target", p) for p in targets]
    for k, (tag, pose) in enumerate(children):
        child = etree.SubElement(element, tag)
        x, y, z = (scale * v for v in pose.position)
        etree.SubElement(child, f"{ns}position", x=f"{x:.4f}", y=f"{y:.4f}", z=f"{z:.4f}")
        q = pose.quat
        etree.SubElement(
            child,
            f"{ns}quaternion",
            q0=f"{q[0]:.9g}",
            q1=f"{q[1]:.9g}",
            q2=f"{q[2]:.9g}",
            q3=f"{q[3]:.9g}",
        )
        child.tail = "\n" + indent + ("  " if k < len(children) - 1 else "")
    element.set("correction-pass", str(correction_pass))
    tree = root.getroottree()  # keeps the comments before the root
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8") + b"\n"


def _indent(element: etree._Element) -> str:
    """The whitespace before the element on its line."""
    previous, parent = element.getprevious(), element.getparent()
    before = previous if previous is not None else parent
    text = None if before is None else before.tail if before is previous else before.text
    return (text or "\n").rsplit("\n", 1)[-1]


def _error(source: str, message: str, line: int = 0) -> TaskFileError:
    return TaskFileError([Problem(source, line or 0, message)])
