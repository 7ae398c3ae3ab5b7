"""The docs as a new user meets them: the README's commands are CI's, every XML example is a
task file that validates, every page that cites a source links to the references."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cell import taskxml
from cell.celldesc import load_cell
from cell.reachability import default_inverse_kinematics
from cell.tasks import Environment

ROOT = Path(__file__).resolve().parents[1]


def _block_after(text: str, heading: str) -> list[str]:
    match = re.search(re.escape(heading) + r"\s*```sh\n(.*?)```", text, re.DOTALL)
    assert match is not None, f"README: no sh block after {heading!r}"
    return [line for line in match.group(1).splitlines() if line.strip()]


def test_ci_runs_the_readme_test_command_which_type_checks_then_tests() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    [command] = _block_after(readme, "Set up and run the tests:")
    assert "mypy" in command
    assert "pytest" in command
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert ci[-1] == command


def test_the_readme_install_is_one_line_without_test_extras() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    [command] = _block_after(readme, "by itself when no cell is reachable):")
    assert "pip install -e . " in command


PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)

FRAGMENTS: dict[tuple[str, str], str] = {
    (
        "task-files.md",
        '<calibrate id="calibrate" around="calibration-centre" mount="c2" poses="10"/>',
    ): ("the calibration tasks as they sit in a sequence; tasks/calibrate.xml holds them whole"),
    ("task-files.md", '<verify id="verify-hexapod" module="hexapod-1" against="hexapod-1.ref"'): (
        "the verify tasks as they sit in a sequence; tasks/hexapod.xml and drill.xml hold them"
    ),
}
"""(page, first line) of an XML example that is not a whole task file, and why it is shown.
The shipped task files these fragments come from are validated by their own tests."""


def blocks(page: Path) -> list[tuple[int, str, str]]:
    """(line, language, text) of every fenced block of a Markdown page."""
    text = page.read_text(encoding="utf-8")
    return [
        (text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2)) for m in FENCE.finditer(text)
    ]


EXAMPLES = [
    pytest.param(page, line, body, id=f"{page.name}:{line}")
    for page in PAGES
    for line, language, body in blocks(page)
    if language == "xml"
]


def test_the_docs_have_xml_examples() -> None:
    assert EXAMPLES


@pytest.mark.parametrize(("page", "line", "body"), EXAMPLES)
def test_every_xml_example_validates_as_a_task_file(
    page: Path, line: int, body: str, tmp_path: Path
) -> None:
    first = body.splitlines()[0]
    if (page.name, first) in FRAGMENTS:
        pytest.skip(FRAGMENTS[page.name, first])
    path = tmp_path / "pasted.xml"
    path.write_text(body, encoding="utf-8")
    environment = Environment.for_cell(load_cell(), None, default_inverse_kinematics())
    result = taskxml.validate(path, environment=environment)
    where = f"{page.relative_to(ROOT)}:{line}"
    assert result.sequence is not None, f"{where}: " + "; ".join(map(str, result.problems))
    # a warning (a tolerance inside U(P) under the simple rule) is what the user is told too
    errors = [problem for problem in result.problems if problem.severity == "error"]
    assert not errors, f"{where}: " + "; ".join(map(str, errors))


def test_every_block_that_looks_like_xml_is_marked_xml() -> None:
    """So that no example escapes the test above by its fence."""
    unmarked = [
        f"{page.name}:{line}"
        for page in PAGES
        for line, language, body in blocks(page)
        if language != "xml" and body.lstrip().startswith("<")
    ]
    assert unmarked == []


def test_every_fragment_listed_is_still_in_the_docs() -> None:
    shown = {(page.name, body.splitlines()[0]) for page in PAGES for _, _, body in blocks(page)}
    assert set(FRAGMENTS) <= shown


def test_every_page_that_cites_a_source_links_to_the_references() -> None:
    cites = re.compile(r"\b(thesis|Bath|seed 00[0-4])\b")
    unlinked = [
        page.name
        for page in PAGES
        if page.name != "references.md"
        and cites.search(page.read_text(encoding="utf-8"))
        and "references.md" not in page.read_text(encoding="utf-8")
    ]
    assert unlinked == []
