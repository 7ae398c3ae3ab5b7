"""Every command works from the README's install (``pip install -e .``, no extras).

The test environment has the ``test`` extra too, so a plain install is stood in for: a
child interpreter refuses to import any installed distribution that ``cell``'s own
dependencies do not bring, then imports every module of the product and asks every
command for its ``--help``. A module that needs a test or bench dependency fails here.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import importlib, importlib.abc, json, pkgutil, sys

allowed, blocked = json.loads(sys.argv[1])

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if top in blocked and top not in allowed:
            raise ImportError(f"{name} is not installed by `pip install -e .`")
        return None

sys.meta_path.insert(0, Refuse())
failed = []
for package in ("cell", "devices"):
    root = importlib.import_module(package)
    for module in pkgutil.walk_packages(root.__path__, f"{package}."):
        if module.name.endswith(".__main__"):
            continue  # runs the command line
        try:
            importlib.import_module(module.name)
        except Exception as exc:
            failed.append(f"import {module.name}: {type(exc).__name__}: {exc}")
from typer.main import get_command
from typer.testing import CliRunner
from cell.cli import app

def commands(group, prefix):
    for name, command in sorted(getattr(group, "commands", {}).items()):
        yield [*prefix, name]
        yield from commands(command, [*prefix, name])

runner = CliRunner()
seen = []
for args in commands(get_command(app), []):
    seen.append(" ".join(args))
    result = runner.invoke(app, [*args, "--help"], prog_name="cell")
    if result.exit_code != 0:
        failed.append(f"cell {' '.join(args)} --help: exit {result.exit_code}: {result.output}")
print(json.dumps({"failed": failed, "commands": seen}))
"""


def _requirement_name(requirement: str) -> str:
    return re.split(r"[\s;<>=!~\[(]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _plain_install() -> set[str]:
    """The distributions ``pip install -e .`` brings: cell's dependencies, without extras."""
    wanted, seen = ["cell"], set()
    while wanted:
        name = wanted.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue
        for requirement in requires:
            if "extra ==" in requirement.replace('"', "'").replace("'", ""):
                continue  # only an extra asks for it
            marker = requirement.partition(";")[2]
            if "extra" in marker:
                continue
            wanted.append(_requirement_name(requirement))
    return seen


def test_every_module_imports_and_every_command_helps_under_a_plain_install() -> None:
    plain = _plain_install()
    allowed, blocked = set(), set()
    for top, distributions in metadata.packages_distributions().items():
        names = {_requirement_name(d) for d in distributions}
        (allowed if names & plain else blocked).add(top)
    blocked -= {"cell", "devices", "tests", "_distutils_hack", "pip", "setuptools", "pkg_resources"}
    assert {"msgpack", "pytest", "hypothesis"} & blocked, "the test extra is what is refused"
    result = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps([sorted(allowed), sorted(blocked)])],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    assert outcome["failed"] == []
    assert {"execute", "dashboard", "bench bus", "bench se3", "agent", "sim"} <= set(
        outcome["commands"]
    )
