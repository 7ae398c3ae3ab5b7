"""Reading any task model from its XML element: attributes to fields, units to SI, lines kept.

One converter serves the core task types and plug-in ones alike: it reads the
model's fields (their `cell.tasks.fields` markers) to know which attribute is a
length or an angle, which child is a pose or a list, and it remembers the line
of every value so that a validation error points at the element it came from.
"""

from __future__ import annotations

import difflib
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from lxml import etree
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.tasks.fields import Quantity, repeated_of, unit_of, xml_name

Loc = tuple[str | int, ...]

POSE_PARTS = ("position", "quaternion", "euler-zyx")

_SCALE = {"mm": 1e-3, "m": 1.0, "rad": 1.0, "deg": math.pi / 180.0}

_FIELD_WORDS = {"quat_wxyz": "<quaternion>", "position_m": "<position>"}

HINTS = {
    # a fix for a wrong value, by XML attribute name
    "gain": "the loop is stable only for 0 < gain < 2 (thesis eq. 4.14); 1 is the thesis's choice",
    "position-tolerance": "a_p of thesis 4.6, typically 0.05 mm",
    "rotation-tolerance": "a_r of thesis 4.6, typically 0.0005 rad",
    "poses": "the co-optimisation needs at least 3 well-spread poses (thesis 6.1.1)",
    "tilt": "the 6DOF reflector works only within ±40° of the beam (thesis 2.1.2)",
}


@dataclass(frozen=True)
class Units:
    """The units a file states on its root element."""

    length: Literal["mm", "m"] = "mm"
    angle: Literal["rad", "deg"] = "rad"

    def scale(self, quantity: Quantity) -> float:
        """Factor from the file's unit to SI."""
        if quantity in (Quantity.LENGTH, Quantity.SPEED):
            return _SCALE[self.length]
        if quantity is Quantity.ANGLE:
            return _SCALE[self.angle]
        return 1.0

    def label(self, quantity: Quantity) -> str:
        return {
            Quantity.LENGTH: self.length,
            Quantity.ANGLE: self.angle,
            Quantity.DURATION: "s",
            Quantity.SPEED: f"{self.length}/s",
        }[quantity]


@dataclass(frozen=True)
class Located:
    """A problem found while reading an element: its line and what is wrong."""

    line: int
    message: str


@dataclass
class _Trace:
    """Where each value came from: its line, its XML name and the text in the file."""

    lines: dict[Loc, int] = field(default_factory=dict)
    names: dict[Loc, str] = field(default_factory=dict)
    raw: dict[Loc, str] = field(default_factory=dict)
    units: dict[Loc, Quantity] = field(default_factory=dict)
    models: dict[Loc, type[BaseModel]] = field(default_factory=dict)
    elements: dict[Loc, str] = field(default_factory=dict)
    problems: list[Located] = field(default_factory=list)


def local_name(element: etree._Element) -> str:
    return etree.QName(element).localname


def child_elements(element: etree._Element) -> list[etree._Element]:
    return [c for c in element if isinstance(c.tag, str)]


def describe(element: etree._Element) -> str:
    """``<adjust id="adj">`` or ``<adjust>``, as messages name an element."""
    ident = element.get("id")
    name = local_name(element)
    return f'<{name} id="{ident}">' if ident else f"<{name}>"


M = TypeVar("M", bound=BaseModel)


def read_model(
    element: etree._Element, model: type[M], units: Units
) -> tuple[M | None, list[Located]]:
    """The model read from ``element``, or None and every problem found, with lines."""
    trace = _Trace()
    data = _read(element, model, units, trace, ())
    if trace.problems:
        return None, trace.problems
    try:
        return model.model_validate(data), []
    except ValidationError as exc:
        return None, [_located(error, element, units, trace) for error in exc.errors()]


def attribute_names(model: type[BaseModel]) -> list[str]:
    """The XML attributes a model reads: its fields that are not poses, lists or models."""
    return [
        name
        for name, (_, info) in _fields(model).items()
        if _model_of(info.annotation) is None and repeated_of(info) is None and name != "pose"
    ]


def _fields(model: type[BaseModel]) -> dict[str, tuple[str, FieldInfo]]:
    """XML name → (field name, field) of a model, without ``sourceline``."""
    return {
        xml_name(name, info): (name, info)
        for name, info in model.model_fields.items()
        if name != "sourceline"
    }


def _read(
    element: etree._Element, model: type[BaseModel], units: Units, trace: _Trace, loc: Loc
) -> dict[str, Any]:
    line = element.sourceline or 0
    trace.lines[loc] = line
    trace.models[loc] = model
    trace.elements[loc] = describe(element)
    fields = _fields(model)
    data: dict[str, Any] = {}
    if "sourceline" in model.model_fields:
        data["sourceline"] = line
    for attribute, text in element.attrib.items():
        qname = etree.QName(attribute)
        if qname.namespace is not None:
            continue  # xmlns-qualified attributes belong to other vocabularies
        name = qname.localname
        if name not in fields:
            trace.problems.append(Located(line, _unknown(element, name, fields)))
            continue
        field_name, info = fields[name]
        field_loc = (*loc, field_name)
        trace.lines[field_loc], trace.names[field_loc], trace.raw[field_loc] = line, name, text
        quantity = unit_of(info)
        if quantity is None:
            data[field_name] = text
            continue
        trace.units[field_loc] = quantity
        try:
            data[field_name] = float(text) * units.scale(quantity)
        except ValueError:
            trace.problems.append(
                Located(line, f'{describe(element)}: {name}="{text}" is not a number')
            )
    pose_parts = [c for c in child_elements(element) if local_name(c) in POSE_PARTS]
    if pose_parts:
        if "pose" in fields:
            data["pose"] = _pose(element, pose_parts, units, trace, (*loc, "pose"))
        else:
            trace.problems.append(
                Located(pose_parts[0].sourceline or line, f"{describe(element)} takes no pose")
            )
    repeated = {
        element_name: (n, info)
        for n, info in model.model_fields.items()
        if (element_name := repeated_of(info)) is not None
    }
    for child in child_elements(element):
        name = local_name(child)
        if name in POSE_PARTS:
            continue
        if name in repeated:
            field_name, info = repeated[name]
            items = data.setdefault(field_name, [])
            items.append(
                _read(child, item_model(info), units, trace, (*loc, field_name, len(items)))
            )
        elif name in fields:
            field_name, info = fields[name]
            data[field_name] = _child_value(child, info, units, trace, (*loc, field_name))
        else:
            trace.problems.append(
                Located(child.sourceline or line, _unknown(element, name, fields, child=True))
            )
    return data


def _child_value(
    child: etree._Element, info: FieldInfo, units: Units, trace: _Trace, loc: Loc
) -> Any:
    trace.lines[loc] = child.sourceline or 0
    target = _model_of(info.annotation)
    if target is PoseModel:
        return _pose(child, child_elements(child), units, trace, loc)
    if target is not None:
        return _read(child, target, units, trace, loc)
    return (child.text or "").strip()


def _pose(
    owner: etree._Element, parts: list[etree._Element], units: Units, trace: _Trace, loc: Loc
) -> dict[str, Any]:
    """position in the length unit; quaternion (scalar-first) or Euler Z'Y'X' in the angle unit."""
    trace.lines[loc] = (parts[0].sourceline if parts else owner.sourceline) or 0
    found = {local_name(p): p for p in parts}
    if "position" not in found:
        trace.problems.append(Located(trace.lines[loc], f"{describe(owner)} needs a <position>"))
        return {}
    data: dict[str, Any] = {}
    try:
        position = _numbers(found["position"], ("x", "y", "z"))
        data["position_m"] = tuple(v * units.scale(Quantity.LENGTH) for v in position)
        if "quaternion" in found:
            trace.lines[(*loc, "quat_wxyz")] = found["quaternion"].sourceline or 0
            data["quat_wxyz"] = _numbers(found["quaternion"], ("q0", "q1", "q2", "q3"))
        elif "euler-zyx" in found:
            alpha, beta, gamma = _numbers(found["euler-zyx"], ("alpha", "beta", "gamma"))
            scale = units.scale(Quantity.ANGLE)
            rotation = Pose.from_euler_zyx((0, 0, 0), alpha * scale, beta * scale, gamma * scale)
            data["quat_wxyz"] = tuple(float(q) for q in rotation.quat)
    except _BadNumberError as exc:
        trace.problems.append(Located(exc.line, str(exc)))
    return data


class _BadNumberError(ValueError):
    def __init__(self, message: str, line: int) -> None:
        super().__init__(message)
        self.line = line


def _numbers(element: etree._Element, names: tuple[str, ...]) -> tuple[float, ...]:
    values = []
    for name in names:
        text = element.get(name)
        try:
            value = float(text) if text is not None else math.nan
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            got = "missing" if text is None else f'"{text}"'
            raise _BadNumberError(
                f"<{local_name(element)}> needs a finite number {name}=, got {got}",
                element.sourceline or 0,
            )
        values.append(value)
    return tuple(values)


def _model_of(annotation: Any) -> type[BaseModel] | None:
    for candidate in (annotation, *typing.get_args(annotation)):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            return candidate
    return None


def item_model(info: FieldInfo) -> type[BaseModel]:
    """The model of the items of a `Repeated` list field."""
    for arg in typing.get_args(info.annotation):
        model = _model_of(arg)
        if model is not None:
            return model
    raise TypeError(f"a Repeated field must hold models, got {info.annotation!r}")


def _unknown(
    element: etree._Element, name: str, fields: dict[str, Any], child: bool = False
) -> str:
    known = sorted(fields)
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    what = f"element <{name}>" if child else f"attribute {name!r}"
    return f"{describe(element)} has no {what}{hint} (it takes: {', '.join(known) or 'nothing'})"


def _located(error: Any, element: etree._Element, units: Units, trace: _Trace) -> Located:
    loc: Loc = tuple(error["loc"])
    prefix = loc
    while prefix and prefix not in trace.lines:
        prefix = prefix[:-1]
    line = trace.lines.get(prefix, element.sourceline or 0)
    owner_loc = loc
    while owner_loc and owner_loc not in trace.elements:
        owner_loc = owner_loc[:-1]
    where = trace.elements.get(owner_loc, describe(element))
    name = trace.names.get(loc)
    message = _pydantic_message(error, trace.units.get(loc), units)
    if name is not None:
        hint = f" ({HINTS[name]})" if name in HINTS else ""
        return Located(line, f'{where}: {name}="{trace.raw[loc]}" {message}{hint}')
    field_name = next((p for p in reversed(loc) if isinstance(p, str)), "")
    owner = trace.models.get(loc[:-1])
    if owner is None or field_name not in owner.model_fields:
        return Located(line, f"{where}: {message}")
    xml = xml_name(field_name, owner.model_fields[field_name])
    if error["type"] == "missing":
        need = "a <position>" if xml == "pose" else f'{xml}="..."'
        return Located(line, f"{where} needs {need}")
    return Located(line, f"{where}: {xml} {message}")


def _pydantic_message(error: Any, quantity: Quantity | None, units: Units) -> str:
    kind, ctx = error["type"], error.get("ctx") or {}
    bounds = {
        "greater_than": ("must be greater than", "gt"),
        "greater_than_equal": ("must be at least", "ge"),
        "less_than": ("must be less than", "lt"),
        "less_than_equal": ("must be at most", "le"),
    }
    if kind in bounds:
        words, key = bounds[kind]
        bound = float(ctx[key])
        if quantity is not None:
            return f"{words} {bound / units.scale(quantity):g} {units.label(quantity)}"
        return f"{words} {bound:g}"
    message = str(error["msg"]).removeprefix("Value error, ")
    for field_name, words in _FIELD_WORDS.items():
        message = message.replace(field_name, words)
    return message.replace("Input should be", "must be").replace("String should", "must")
