"""The driver registry: shipped drivers, plug-ins through entry points, the CLI."""

from __future__ import annotations

from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
from typer.testing import CliRunner

import devices.drivers as drivers
from cell.cli import app
from devices.drivers import DriverContext, DriverRegistry, DriverType, DriverTypeError

PLUGIN = DriverType("robot", "acme", lambda context: ("acme", context.config), "ACME's robot")


def _entry_points(*points: EntryPoint):
    def fake(group: str):
        return [p for p in points if p.group == group]

    return fake


def test_a_plug_in_registers_through_the_entry_point_group(monkeypatch) -> None:
    point = EntryPoint("robot.acme", "tests.drivers.test_registry:PLUGIN", "cell.drivers")
    monkeypatch.setattr(drivers, "entry_points", _entry_points(point))
    registry = DriverRegistry.default()
    driver = registry.get("robot", "acme")
    assert driver.origin.startswith("plug-in entry point 'robot.acme'")
    built = driver.build(DriverContext(None, None, None, Path("acme.toml")))  # type: ignore[arg-type]
    assert built == ("acme", Path("acme.toml"))
    assert {d.name for d in registry.of_kind("robot")} == {"sim", "rsi", "egm", "acme"}


@pytest.mark.parametrize(
    ("point", "problem"),
    [
        (
            EntryPoint("robot.acme", "tests.drivers.test_registry:nothing", "cell.drivers"),
            "nothing",
        ),
        (EntryPoint("robot.other", "tests.drivers.test_registry:PLUGIN", "cell.drivers"), "named"),
        (
            EntryPoint(
                "robot.acme",
                "tests.drivers.test_registry:test_a_plug_in_registers_through_the_entry_point_group",
                "cell.drivers",
            ),
            "DriverType",
        ),
    ],
)
def test_a_broken_plug_in_is_kept_aside_with_its_reason(monkeypatch, point, problem) -> None:
    monkeypatch.setattr(drivers, "entry_points", _entry_points(point))
    registry = DriverRegistry.default()
    assert len(registry.broken) == 1
    assert problem in registry.broken[0]
    assert registry.get("robot", "rsi")  # the others still load


def test_a_plug_in_cannot_take_a_shipped_name(monkeypatch) -> None:
    clash = DriverType("robot", "rsi", lambda c: None, "an impostor")
    monkeypatch.setattr(drivers, "CLASH", clash, raising=False)
    point = EntryPoint("robot.rsi", "devices.drivers:CLASH", "cell.drivers")
    monkeypatch.setattr(drivers, "entry_points", _entry_points(point))
    registry = DriverRegistry.default()
    assert "already registered" in registry.broken[0]


def test_an_unknown_driver_names_the_installed_ones() -> None:
    with pytest.raises(DriverTypeError, match="available drivers: sim, rsi, egm"):
        DriverRegistry.default().get("robot", "kuka")


def test_a_driver_that_needs_a_config_says_so() -> None:
    with pytest.raises(DriverTypeError, match="--driver-config"):
        DriverRegistry.default().get("robot", "rsi").build(
            DriverContext(None, None, None, None)  # type: ignore[arg-type]
        )


def test_cell_agent_lists_the_drivers_and_refuses_an_unknown_one() -> None:
    runner = CliRunner()
    listed = runner.invoke(app, ["agent", "--list-drivers"], prog_name="cell")
    assert listed.exit_code == 0, listed.output
    lines = listed.output.splitlines()
    assert any(line.split()[:2] == ["robot", "rsi"] for line in lines)
    assert any(line.split()[:2] == ["robot", "egm"] for line in lines)
    assert any(line.split()[:2] == ["tracker", "sim"] for line in lines)
    only = runner.invoke(app, ["agent", "plc", "--list-drivers"], prog_name="cell")
    listed_plc = sorted(line.split()[1] for line in only.output.splitlines())
    assert {line.split()[0] for line in only.output.splitlines()} == {"plc"}
    assert listed_plc == ["ads", "sim"]
    refused = runner.invoke(app, ["agent", "robot", "--driver", "kuka"], prog_name="cell")
    assert refused.exit_code == 2
    assert "unknown driver 'kuka'" in refused.output
