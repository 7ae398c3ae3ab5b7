"""Import of a task file: safe parse, schema, models in SI, then the checks before anything moves.

Every problem is collected with its ``file:line``. The stages stop where going
on would only repeat one mistake: a file that is not well-formed XML, declares
a DTD or speaks another format version is reported and left; schema and model
errors are all reported together, with the name checks of the tasks that could
be read; the plant-state checks (docking order, reach) run once the file reads
cleanly.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from cell.celldesc import load_cell
from cell.reachability import default_inverse_kinematics
from cell.tasks.checks import Environment, Problem, check_sequence
from cell.tasks.model import CORE_NAMESPACE, TaskModel
from cell.tasks.references import References
from cell.tasks.registry import TaskRegistry
from cell.tasks.sequence import TaskSequence
from cell.taskxml.convert import (
    Located,
    Units,
    attribute_names,
    child_elements,
    item_model,
    local_name,
    read_model,
)
from cell.taskxml.schema import readable, schema

FORMAT_VERSION = "1"
MAX_FILE_BYTES = 16 * 1024 * 1024
_DOCTYPE = re.compile(rb"<!DOCTYPE", re.IGNORECASE)
_NAMESPACE_VERSION = re.compile(r"^urn:cell:tasks:(\d+)$")


class TaskFileError(ValueError):
    """A task file that cannot run; ``problems`` holds each ``file:line: ...``."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems if p.severity == "error"))


@dataclass(frozen=True)
class Validation:
    """The outcome of reading a task file: the sequence if it can run, and every problem."""

    sequence: TaskSequence | None
    problems: list[Problem]

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]


def load(
    path: str | Path,
    *,
    environment: Environment | None = None,
    registry: TaskRegistry | None = None,
) -> TaskSequence:
    """Read, validate and check a task file; raise `TaskFileError` with every problem."""
    result = validate(path, environment=environment, registry=registry)
    if result.sequence is None:
        raise TaskFileError(result.problems)
    return result.sequence


def validate(
    path: str | Path,
    *,
    environment: Environment | None = None,
    registry: TaskRegistry | None = None,
) -> Validation:
    """Read a task file and report every problem; the sequence is None if any is an error.

    Without ``environment`` the default cell description is used and reach is
    checked only if the kinematics and a base placement are known.
    """
    if environment is None:
        cell = load_cell()
        environment = Environment(cell, inverse_kinematics=default_inverse_kinematics(cell))
    registry = registry if registry is not None else TaskRegistry.default()
    return _Reader(Path(path), environment, registry).run()


class _Reader:
    def __init__(self, path: Path, environment: Environment, registry: TaskRegistry) -> None:
        self.path = path
        self.environment = environment
        self.registry = registry
        self.problems: list[Problem] = []
        self.schema_lines: set[int] = set()
        self.unreadable: set[str] = set()

    def error(self, line: int, message: str) -> None:
        self.problems.append(Problem(str(self.path), line, message))

    def warning(self, line: int, message: str) -> None:
        self.problems.append(Problem(str(self.path), line, message, "warning"))

    def _located(self, found: list[Located]) -> None:
        for problem in found:
            self.error(problem.line, problem.message)

    def _done(self, sequence: TaskSequence | None = None) -> Validation:
        problems = sorted(self.problems, key=lambda p: p.line)
        failed = any(p.severity == "error" for p in problems)
        return Validation(None if failed else sequence, problems)

    def run(self) -> Validation:
        data = self._read_bytes()
        if data is None:
            return self._done()
        root = self._parse(data)
        if root is None or not self._check_root(root):
            return self._done()
        if not self._check_schema(root):
            return self._done()  # the root's units or version are wrong: nothing reads right
        units = Units(root.get("length-unit", "mm"), root.get("angle-unit", "rad"))  # type: ignore[arg-type]
        references = self._references(root, units)
        tasks = self._tasks(root, units)
        description = root.findtext(f"{{{CORE_NAMESPACE}}}description") or ""
        sequence = TaskSequence(
            source=self.path,
            sha256=hashlib.sha256(data).hexdigest(),
            name=root.get("name"),
            description=" ".join(description.split()) or None,
            length_unit=units.length,
            angle_unit=units.angle,
            references=references,
            tasks=tuple(tasks),
        )
        clean = not self.problems
        self.problems.extend(
            check_sequence(
                sequence, self.environment, plant_state=clean, unreadable=frozenset(self.unreadable)
            )
        )
        return self._done(sequence)

    # -- stages ------------------------------------------------------------------------
    def _read_bytes(self) -> bytes | None:
        try:
            size = self.path.stat().st_size
            if size > MAX_FILE_BYTES:
                self.error(0, f"is {size} bytes; task files are limited to {MAX_FILE_BYTES}")
                return None
            data = self.path.read_bytes()
        except OSError as exc:
            self.error(0, f"cannot read the task file: {exc.strerror or exc}")
            return None
        doctype = _DOCTYPE.search(data)
        if doctype is not None:
            self._refuse_doctype(data.count(b"\n", 0, doctype.start()) + 1)
            return None
        return data

    def _refuse_doctype(self, line: int) -> None:
        self.error(
            line,
            "a <!DOCTYPE> is not allowed in a task file: entities and external DTDs are "
            "refused for safety; remove the declaration",
        )

    def _parse(self, data: bytes) -> etree._Element | None:
        parser = etree.XMLParser(
            resolve_entities=False,
            no_network=True,
            load_dtd=False,
            dtd_validation=False,
            huge_tree=False,
            remove_comments=False,
        )
        try:
            root = etree.fromstring(data, parser, base_url=str(self.path))
        except etree.XMLSyntaxError as exc:
            message = re.sub(r", line \d+, column \d+$", "", str(exc.msg))
            self.error(exc.lineno or 0, f"not well-formed XML: {message}")
            return None
        docinfo = root.getroottree().docinfo
        if docinfo.doctype:  # a DTD the byte scan could not see (UTF-16)
            self._refuse_doctype(1)
            return None
        _start_lines(root, data.decode(docinfo.encoding or "utf-8", errors="replace"))
        return root

    def _check_root(self, root: etree._Element) -> bool:
        line = root.sourceline or 1
        qname = etree.QName(root)
        expected = f'<tasks xmlns="{CORE_NAMESPACE}" version="{FORMAT_VERSION}">'
        if qname.localname != "tasks":
            self.error(line, f"the root element is <{qname.localname}>; a task file has {expected}")
            return False
        other = _NAMESPACE_VERSION.match(qname.namespace or "")
        if other is not None and other[1] != FORMAT_VERSION:
            self.error(
                line,
                f'the file is task format {other[1]} (xmlns="{qname.namespace}"); this cell '
                f"reads format {FORMAT_VERSION}: export format {FORMAT_VERSION} from CAD or "
                "upgrade cell",
            )
            return False
        if qname.namespace != CORE_NAMESPACE:
            found = f'xmlns="{qname.namespace}"' if qname.namespace else "no namespace"
            self.error(line, f"the root <tasks> has {found}; a task file has {expected}")
            return False
        version = root.get("version")
        if version != FORMAT_VERSION:
            got = f'version="{version}"' if version is not None else "no version"
            self.error(
                line,
                f'the root <tasks> has {got}; this cell reads version="{FORMAT_VERSION}": '
                "export that version from CAD",
            )
            return False
        return True

    def _check_schema(self, root: etree._Element) -> bool:
        """Validate against the XSD; False when the root's own attributes are wrong."""
        xsd = schema()
        if xsd.validate(root):
            return True
        root_ok = True
        for entry in xsd.error_log:
            self.error(entry.line, readable(entry.message, self._attributes))
            self.schema_lines.add(entry.line)
            if entry.line == root.sourceline and "attribute" in entry.message:
                root_ok = False
        return root_ok

    def _attributes(self, element: str) -> list[str]:
        task_type = self.registry.get(f"{{{CORE_NAMESPACE}}}{element}")
        return [] if task_type is None else attribute_names(task_type.model)

    def _reported(self, element: etree._Element) -> bool:
        """The schema already reported a problem in this element or below it."""
        if not self.schema_lines:
            return False
        return any(e.sourceline in self.schema_lines for e in element.iter())

    def _references(self, root: etree._Element, units: Units) -> References:
        section = root.find(f"{{{CORE_NAMESPACE}}}references")
        if section is None:
            return References()
        items: dict[str, list[object]] = {"location": [], "drill-frame": [], "offset": []}
        fields = {"location": "locations", "drill-frame": "drill_frames", "offset": "offsets"}
        for child in child_elements(section):
            name = local_name(child)
            if name not in items:
                continue  # the schema reported it
            if self._reported(child):
                self._unreadable(child)
                continue
            model = item_model(References.model_fields[fields[name]])
            value, found = read_model(child, model, units)
            self._located(found)
            if value is not None:
                items[name].append(value)
            else:
                self._unreadable(child)
        return References(**{fields[k]: tuple(v) for k, v in items.items()})

    def _tasks(self, root: etree._Element, units: Units) -> list[TaskModel]:
        section = root.find(f"{{{CORE_NAMESPACE}}}sequence")
        tasks: list[TaskModel] = []
        if section is None:
            return tasks
        for element in child_elements(section):
            qname = etree.QName(element)
            task_type = self.registry.get(qname.text)
            if task_type is None:
                if qname.namespace != CORE_NAMESPACE:
                    self.error(element.sourceline or 0, self._unknown_plugin(qname))
                continue  # a core element the schema does not know: reported there
            if self._reported(element):
                self._unreadable(element)
                continue
            task, found = read_model(element, task_type.model, units)
            self._located(found)
            if task is not None:
                tasks.append(task)
            else:
                self._unreadable(element)
        return tasks

    def _unreadable(self, element: etree._Element) -> None:
        """Remember the names an unreadable element defines, so they are not reported again."""
        self.unreadable.update(
            value for key in ("id", "save-as") if (value := element.get(key)) is not None
        )

    def _unknown_plugin(self, qname: etree.QName) -> str:
        installed = sorted(t.qname for t in self.registry if t.model.NAMESPACE != CORE_NAMESPACE)
        known = ", ".join(installed) or "none"
        message = (
            f"no installed task type is <{qname.localname}> in namespace {qname.namespace!r}; "
            f"plug-in task types: {known}. Install the plug-in package that provides it"
        )
        if self.registry.broken:
            message += "; plug-ins that failed to load: " + "; ".join(self.registry.broken)
        return message


def _start_lines(root: etree._Element, text: str) -> None:
    """Point each element's line at its start tag, where people look for it.

    libxml2 numbers an element by the line where its start tag ends, which for
    a tag spread over several lines is its last attribute's line.
    """
    lines = text.splitlines()
    for element in root.iter():
        line = element.sourceline
        if not isinstance(element.tag, str) or line is None:
            continue
        qname = etree.QName(element)
        written = f"{element.prefix}:{qname.localname}" if element.prefix else qname.localname
        tag = re.compile(rf"<{re.escape(written)}(\s|/|>|$)")
        for candidate in range(line, max(line - 50, 0), -1):
            if candidate <= len(lines) and tag.search(lines[candidate - 1]):
                element.sourceline = candidate  # type: ignore[misc]  # writable in lxml
                break
