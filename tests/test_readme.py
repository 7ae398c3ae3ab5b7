"""The README's commands are the ones CI runs, and each is one line to paste."""

from __future__ import annotations

import re
from pathlib import Path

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
    [command] = _block_after(readme, "it starts\nby itself when no cell is reachable):")
    assert "pip install -e . " in command
