"""The KUKA RSI configuration the robot controller uses, read so that the driver cannot disagree.

Three files on the controller define an RSI connection (docs/drivers.md):

- the Ethernet configuration (``<ROOT><CONFIG>`` with ``IP_NUMBER``, ``PORT``, ``SENTYPE``,
  ``ONLYSEND``; ``<SEND>`` and ``<RECEIVE>`` list the ``ELEMENT`` s with ``TAG``, ``TYPE``,
  ``INDX`` and ``HOLDON``): which elements the robot sends, which it expects back;
- the RSI context (``.rsi.xml``, KR C4 / RSI 3-4: ``<RSIObjects><RSIObject ObjType=...>``;
  or ``.rsix``, RSI 5: ``<RsiContext>`` with ``<RsiObject>``): the ``ETHERNET`` object's
  ``Timeout`` (late answers tolerated in a row) and ``Precision``, the ``POSCORR`` limits
  (``LowerLimX`` … ``UpperLimZ`` mm, ``MaxRotAngle`` °, around the start pose), the
  ``POSCORRMON`` ones (``MaxTrans`` mm, ``MaxRotAngle`` °), ``AXISCORR`` /
  ``AXISCORRMON`` for axis corrections, and ``LIMIT`` objects on the correction signals;
- the KRL program, whose ``RSI_ON(#RELATIVE)`` or ``RSI_ON(#ABSOLUTE)`` sets the mode.

Parameters are read by name, case-insensitively, so both context formats serve.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from lxml import etree

from devices.robot.driver_config import DriverConfigError

__all__ = ["Element", "RsiConfig", "RsiConfigError", "load_rsi_config"]

CORRECTION_AXES = ("X", "Y", "Z", "A", "B", "C")
JOINT_AXES = ("A1", "A2", "A3", "A4", "A5", "A6")
_MODE = re.compile(r"RSI_ON\s*\(\s*#(RELATIVE|ABSOLUTE)\s*\)", re.IGNORECASE)


class RsiConfigError(DriverConfigError):
    """An RSI configuration the driver cannot use; the message names the file and line."""


@dataclass(frozen=True)
class Element:
    """One ``<ELEMENT>``: ``TAG`` split into the XML element and attribute (``RKorr.X``:
    ``RKorr``, ``X``; ``DEF_RIst``: ``RIst``, None), its ``TYPE``, ``INDX``, ``HOLDON``."""

    tag: str
    element: str
    attribute: str | None
    type: str
    index: str
    holdon: bool
    line: int


@dataclass(frozen=True)
class RsiConfig:
    """What the driver needs of the controller's RSI configuration (lengths mm, angles °)."""

    ethernet_file: Path
    context_file: Path | None
    ip: str
    port: int
    sentype: str
    send: tuple[Element, ...]
    receive: tuple[Element, ...]
    mode: Literal["relative", "absolute"]
    timeout_packets: int | None = None  # ETHERNET Timeout
    precision: int = 4  # ETHERNET Precision: decimals of the answer's values
    lower_mm: tuple[float, float, float] = (-math.inf,) * 3  # POSCORR LowerLimX..Z
    upper_mm: tuple[float, float, float] = (math.inf,) * 3
    max_rot_deg: float = math.inf  # POSCORR MaxRotAngle
    mon_trans_mm: float = math.inf  # POSCORRMON MaxTrans
    mon_rot_deg: float = math.inf  # POSCORRMON MaxRotAngle
    axis_lower_deg: tuple[float, ...] = (-math.inf,) * 6  # AXISCORR LowerLimA1..A6
    axis_upper_deg: tuple[float, ...] = (math.inf,) * 6
    axis_mon_deg: tuple[float, ...] = (math.inf,) * 6  # AXISCORRMON MaxA1..A6
    signal_limits: dict[int, tuple[float, float]] = field(default_factory=dict)
    """LIMIT objects on the Ethernet object's outputs: channel (INDX) → (lower, upper)."""

    @property
    def cartesian(self) -> bool:
        """The answer carries RKorr (else AK, axis corrections)."""
        return any(e.element == "RKorr" for e in self.receive)

    def sends(self, element: str) -> bool:
        return any(e.element == element for e in self.send)

    def receives(self, element: str) -> bool:
        return any(e.element == element for e in self.receive)

    @property
    def user_receive(self) -> tuple[Element, ...]:
        """The RECEIVE elements that are neither RKorr nor AK: the driver's user elements."""
        return tuple(e for e in self.receive if e.element not in ("RKorr", "AK"))

    def step_limit(self, element: str, attribute: str) -> float:
        """The LIMIT object's bound on one correction signal, inf if it has none."""
        for e in self.receive:
            if e.element == element and e.attribute == attribute and e.index.isdigit():
                lower, upper = self.signal_limits.get(int(e.index), (-math.inf, math.inf))
                return min(-lower, upper)
        return math.inf


def _parse(file: Path) -> etree._Element:
    parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)
    try:
        return etree.parse(str(file), parser).getroot()
    except OSError:
        raise RsiConfigError(f"{file}: no such RSI configuration file") from None
    except etree.XMLSyntaxError as exc:
        raise RsiConfigError(f"{file}:{exc.lineno}: not well-formed XML: {exc.msg}") from None


def _local(tag: object) -> str:
    return etree.QName(tag).localname if isinstance(tag, str) else ""


def _elements(file: Path, root: etree._Element, section: str) -> tuple[Element, ...]:
    block = root.find(section)
    if block is None:
        return ()
    out = []
    for node in block.iter("ELEMENT"):
        tag = node.get("TAG")
        if not tag:
            raise RsiConfigError(f"{file}:{node.sourceline}: an ELEMENT of {section} has no TAG")
        name = tag[4:] if tag.upper().startswith("DEF_") else tag
        element, _, attribute = name.partition(".")
        out.append(
            Element(
                tag=tag,
                element=element,
                attribute=attribute or None,
                type=(node.get("TYPE") or "DOUBLE").upper(),
                index=node.get("INDX") or "",
                holdon=(node.get("HOLDON") or "0").strip() == "1",
                line=node.sourceline or 0,
            )
        )
    return tuple(out)


def _text(file: Path, root: etree._Element, path: str) -> str:
    node = root.find(path)
    if node is None or not (node.text or "").strip():
        raise RsiConfigError(f"{file}: no <{path}>; the Ethernet configuration needs it")
    return (node.text or "").strip()


def _context(file: Path) -> dict[str, dict[str, str]]:
    """``{OBJTYPE: {parameter name (upper): value}}``; LIMIT objects keyed ``LIMIT:<channel>``."""
    root = _parse(file)
    zero_based = _local(root.tag).upper() == "RSICONTEXT"  # RSI 5 numbers channels from 0
    objects: dict[str, dict[str, str]] = {}
    for node in root.iter():
        if _local(node.tag).upper() != "RSIOBJECT":
            continue
        attributes = {k.upper(): v for k, v in node.attrib.items()}
        kind = attributes.get("OBJTYPE", "").upper()
        params = {}
        for child in node.iter():
            if _local(child.tag).upper() == "PARAMETER":
                name = (child.get("Name") or child.get("NAME") or "").upper()
                params[name] = child.get("ParamValue") or child.get("PARAMVALUE") or ""
        if kind == "LIMIT":
            for child in node.iter():
                if _local(child.tag).upper() == "INPUT":
                    channel = child.get("OutIdx") or child.get("OUTIDX") or ""
                    if channel.isdigit() and zero_based:
                        channel = str(int(channel) + 1)
                    objects[f"LIMIT:{channel}"] = params
        else:
            objects.setdefault(kind, params)
    return objects


def _number(file: Path, params: dict[str, str], name: str, default: float) -> float:
    value = params.get(name.upper())
    if value is None or value == "":
        return default
    try:
        number = float(value)
    except ValueError:
        raise RsiConfigError(f"{file}: parameter {name} = {value!r} is not a number") from None
    if math.isnan(number):
        raise RsiConfigError(f"{file}: parameter {name} is not a number")
    return number


def load_rsi_config(
    ethernet: str | Path,
    context: str | Path | None = None,
    program: str | Path | None = None,
    mode: str | None = None,
) -> RsiConfig:
    """Read the controller's RSI files; ``mode`` stands in for the KRL program's RSI_ON."""
    file = Path(ethernet)
    root = _parse(file)
    if root.tag != "ROOT":
        raise RsiConfigError(
            f"{file}: an RSI Ethernet configuration has <ROOT>, not <{_local(root.tag)}>"
        )
    ip = _text(file, root, "CONFIG/IP_NUMBER")
    try:
        port = int(_text(file, root, "CONFIG/PORT"))
    except ValueError:
        raise RsiConfigError(f"{file}: <PORT> must be a number") from None
    if not 0 < port < 65536:
        raise RsiConfigError(f"{file}: <PORT> {port} is not a UDP port")
    sentype = _text(file, root, "CONFIG/SENTYPE")
    onlysend = root.find("CONFIG/ONLYSEND")
    if onlysend is not None and (onlysend.text or "").strip().upper() == "TRUE":
        raise RsiConfigError(
            f"{file}:{onlysend.sourceline}: ONLYSEND is TRUE: the robot expects no answer, so "
            "it takes no correction; set it FALSE"
        )
    send = _elements(file, root, "SEND")
    receive = _elements(file, root, "RECEIVE")
    if not any(e.element in ("RKorr", "AK") for e in receive):
        raise RsiConfigError(
            f"{file}: <RECEIVE> has neither RKorr nor AK elements: nothing to correct with"
        )
    for element in ("RIst", "AIPos"):
        if not any(e.element == element for e in send):
            raise RsiConfigError(
                f"{file}: <SEND> lacks DEF_{element}: the driver needs the robot's actual pose "
                'and axes (add <ELEMENT TAG="DEF_' + element + '" TYPE="DOUBLE" '
                'INDX="INTERNAL"/>)'
            )
    if program is not None:
        krl = Path(program)
        try:
            found = _MODE.search(krl.read_text(encoding="latin-1"))
        except OSError:
            raise RsiConfigError(f"{krl}: no such KRL program") from None
        if found is None:
            raise RsiConfigError(f"{krl}: no RSI_ON(#RELATIVE) or RSI_ON(#ABSOLUTE) in it")
        mode = found.group(1).lower()
    if mode not in ("relative", "absolute"):
        raise RsiConfigError(
            f"{file}: the correction mode is unknown: name the KRL program (program = ...) "
            "or give mode = 'relative' or 'absolute'"
        )
    if mode == "relative":
        held = [e for e in receive if e.element in ("RKorr", "AK") and e.holdon]
        if held:
            e = held[0]
            raise RsiConfigError(
                f'{file}:{e.line}: {e.tag} has HOLDON="1" in relative mode: a late answer '
                'would repeat the last increment every cycle; set HOLDON="0"'
            )
    values: dict[str, object] = {}
    if context is not None:
        context_file = Path(context)
        objects = _context(context_file)
        ethernet_params = objects.get("ETHERNET", {})
        timeout = _number(context_file, ethernet_params, "Timeout", -1)
        values["timeout_packets"] = int(timeout) if timeout >= 0 else None
        values["precision"] = int(_number(context_file, ethernet_params, "Precision", 4))
        pos = objects.get("POSCORR", {})
        values["lower_mm"] = tuple(
            _number(context_file, pos, f"LowerLim{a}", -math.inf) for a in "XYZ"
        )
        values["upper_mm"] = tuple(
            _number(context_file, pos, f"UpperLim{a}", math.inf) for a in "XYZ"
        )
        values["max_rot_deg"] = _number(context_file, pos, "MaxRotAngle", math.inf)
        mon = objects.get("POSCORRMON", {})
        values["mon_trans_mm"] = _number(context_file, mon, "MaxTrans", math.inf)
        values["mon_rot_deg"] = _number(context_file, mon, "MaxRotAngle", math.inf)
        axis = objects.get("AXISCORR", {})
        values["axis_lower_deg"] = tuple(
            _number(context_file, axis, f"LowerLim{a}", -math.inf) for a in JOINT_AXES
        )
        values["axis_upper_deg"] = tuple(
            _number(context_file, axis, f"UpperLim{a}", math.inf) for a in JOINT_AXES
        )
        axis_mon = objects.get("AXISCORRMON", {})
        values["axis_mon_deg"] = tuple(
            _number(context_file, axis_mon, f"Max{a}", math.inf) for a in JOINT_AXES
        )
        limits = {}
        for key, params in objects.items():
            if key.startswith("LIMIT:") and key[6:].isdigit():
                lower = _number(context_file, params, "LowerLimit", -math.inf)
                upper = _number(context_file, params, "UpperLimit", math.inf)
                limits[int(key[6:])] = (lower, upper)
        values["signal_limits"] = limits
        cartesian = any(e.element == "RKorr" for e in receive)
        if cartesian and "POSCORR" not in objects:
            raise RsiConfigError(
                f"{context_file}: the answer carries RKorr but the context has no POSCORR object"
            )
        if not cartesian and "AXISCORR" not in objects:
            raise RsiConfigError(
                f"{context_file}: the answer carries AK but the context has no AXISCORR object"
            )
    else:
        context_file = None
    return RsiConfig(
        ethernet_file=file,
        context_file=context_file,
        ip=ip,
        port=port,
        sentype=sentype,
        send=send,
        receive=receive,
        mode=mode,  # type: ignore[arg-type]
        **values,  # type: ignore[arg-type]
    )
