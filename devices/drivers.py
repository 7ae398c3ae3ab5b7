"""The driver registry: which drivers an agent of each device kind can run, and how to build one.

The drivers shipped with the product are registered here; a plug-in package adds its own
through the ``cell.drivers`` entry point group, so a new protocol needs no change to the
product (as task types do, `cell.tasks.registry`). In its ``pyproject.toml``::

    [project.entry-points."cell.drivers"]
    "robot.acme" = "acme_cell.robot:DRIVER"

The entry point's name is ``<kind>.<name>`` and it names a `DriverType`. ``cell agent
robot --driver acme --driver-config acme.toml`` then builds it through its factory, and
``cell agent --list-drivers`` lists every installed one. A driver implements its kind's
protocol (`PROTOCOLS`), which a type checker and the conformance test (tests/drivers) hold
it to.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cell.bus import Bus
    from cell.celldesc import CellDescription
    from cell.protocol import DeviceId

__all__ = [
    "CORE_DRIVERS",
    "ENTRY_POINT_GROUP",
    "PROTOCOLS",
    "DriverContext",
    "DriverRegistry",
    "DriverType",
    "DriverTypeError",
]

ENTRY_POINT_GROUP = "cell.drivers"

KINDS = ("tracker", "robot", "plc", "module")

PROTOCOLS = {
    "tracker": "devices.tracker.driver:TrackerDriver",
    "robot": "devices.robot.driver:RobotDriver",
    "plc": "devices.plc.driver:PlcDriver",
    "module": "devices.module.driver:ModuleDriver",
}
"""The protocol each kind's drivers implement (module:attribute)."""


class DriverTypeError(ValueError):
    """A driver that cannot be registered or built; the message names it and what to do."""


@dataclass(frozen=True)
class DriverContext:
    """What a driver's factory gets: the agent's bus and device, the cell, its config file."""

    bus: Bus
    device: DeviceId
    cell: CellDescription
    config: Path | None = None
    """``--driver-config``: the driver's own configuration file, None if not given."""


@dataclass(frozen=True)
class DriverType:
    """A driver an agent can run: its kind, its name, and the factory that builds it.

    ``factory`` is a callable ``(DriverContext) -> driver`` or a ``"module:attribute"``
    naming one, imported only when the driver is built (listing stays cheap).
    ``config`` says what ``--driver-config`` must name; empty when the driver needs none.
    """

    kind: str
    name: str
    factory: str | Callable[[DriverContext], Any]
    summary: str
    config: str = ""
    origin: str = "core"

    @property
    def key(self) -> str:
        return f"{self.kind}.{self.name}"

    def build(self, context: DriverContext) -> Any:
        """The driver for ``context``; a bad config raises `DriverTypeError` naming the file."""
        if self.config and context.config is None:
            raise DriverTypeError(
                f"the {self.kind} driver {self.name!r} needs --driver-config: {self.config}"
            )
        return _resolve(self.factory, self.origin)(context)


def _resolve(factory: str | Callable[[DriverContext], Any], origin: str) -> Callable[..., Any]:
    if callable(factory):
        return factory
    module, _, attribute = factory.partition(":")
    try:
        value: Any = importlib.import_module(module)
        for part in attribute.split("."):
            value = getattr(value, part)
    except (ImportError, AttributeError) as exc:
        raise DriverTypeError(
            f"{origin}: cannot load the driver factory {factory!r}: {exc}"
        ) from exc
    return value


CORE_DRIVERS = (
    DriverType(
        "tracker", "sim", "devices.drivers:sim_tracker",
        "the simulated tracker of the simulated cell (LTD800 or ION noise)",
    ),
    DriverType(
        "robot", "sim", "devices.drivers:sim_robot",
        "the simulated IRB4400 of the simulated cell, stepped at 4 ms",
    ),
    DriverType(
        "robot", "rsi", "devices.robot.rsi:RsiDriver.from_context",
        "KUKA RSI over UDP/XML: answers <Rob> with <Sen> RKorr/AK every 4 or 12 ms",
        config="a TOML file naming the RSI Ethernet and context XML files (docs/drivers.md)",
    ),
    DriverType(
        "robot", "egm", "devices.robot.egm:EgmDriver.from_context",
        "ABB EGM over UDP/protobuf: answers EgmRobot with EgmSensor every 4 ms",
        config="a TOML file with the EGM port and guards (docs/drivers.md)",
    ),
    DriverType(
        "plc", "sim", "devices.drivers:sim_plc",
        "the simulated PLC of the simulated cell (EtherCAT cycle, interlocks)",
    ),
    DriverType(
        "plc", "ads", "devices.plc.ads:AdsPlcDriver.from_context",
        "a Beckhoff TwinCAT PLC over ADS (pyads): process image, notifications, e-stop",
        config="a TOML file with the PLC's [ads] ams_net_id and ip_address (docs/payload.md)",
    ),
    DriverType(
        "module", "sim", "devices.drivers:sim_module",
        "a simulated fixture module (hexapod or pogo) of the simulated cell",
    ),
)  # fmt: skip


def sim_tracker(context: DriverContext) -> Any:
    from devices.tracker.sim_driver import SimTrackerDriver

    return SimTrackerDriver(context.bus, context.device, context.cell)


def sim_robot(context: DriverContext) -> Any:
    from devices.robot.sim_driver import SimRobotDriver

    return SimRobotDriver(context.bus, context.device, context.cell)


def sim_plc(context: DriverContext) -> Any:
    from devices.plc.sim_driver import SimPlcDriver

    return SimPlcDriver(context.bus, context.device, context.cell)


def sim_module(context: DriverContext) -> Any:
    from devices.module.sim_driver import SimModuleDriver

    return SimModuleDriver(context.bus, context.device, context.cell)


class DriverRegistry:
    """Maps ``<kind>.<name>`` to a `DriverType`."""

    def __init__(self) -> None:
        self._types: dict[str, DriverType] = {}
        self.broken: list[str] = []
        """Plug-in entry points that failed to load, each with its reason."""

    @classmethod
    def core(cls) -> DriverRegistry:
        registry = cls()
        for driver in CORE_DRIVERS:
            registry.register(driver)
        return registry

    @classmethod
    def default(cls) -> DriverRegistry:
        """The shipped drivers and every installed plug-in."""
        registry = cls.core()
        registry.load_entry_points()
        return registry

    def register(self, driver: DriverType) -> None:
        origin = driver.origin
        if driver.kind not in KINDS:
            raise DriverTypeError(
                f"{origin}: driver kind {driver.kind!r} is not one of {', '.join(KINDS)}"
            )
        if not driver.name or not driver.name.replace("_", "").replace("-", "").isalnum():
            raise DriverTypeError(
                f"{origin}: driver name {driver.name!r} must be letters, digits, - or _"
            )
        existing = self._types.get(driver.key)
        if existing is not None:
            raise DriverTypeError(
                f"{origin}: the {driver.kind} driver {driver.name!r} is already registered "
                f"by {existing.origin}"
            )
        self._types[driver.key] = driver

    def load_entry_points(self, group: str = ENTRY_POINT_GROUP) -> None:
        """Register every plug-in of ``group``; one that fails is kept in ``broken``."""
        for entry_point in entry_points(group=group):
            origin = _describe(entry_point)
            try:
                value = entry_point.load()
                if not isinstance(value, DriverType):
                    raise DriverTypeError(f"expected a devices.drivers.DriverType, got {value!r}")
                if value.key != entry_point.name:
                    raise DriverTypeError(
                        f"the entry point is named {entry_point.name!r} but its driver is "
                        f"{value.key!r}; name it <kind>.<name>"
                    )
                self.register(replace(value, origin=origin))
            except Exception as exc:
                self.broken.append(f"{origin}: {exc}")

    def get(self, kind: str, name: str) -> DriverType:
        """The driver ``name`` of ``kind``; `DriverTypeError` lists the installed ones."""
        driver = self._types.get(f"{kind}.{name}")
        if driver is None:
            names = ", ".join(d.name for d in self.of_kind(kind)) or "none"
            raise DriverTypeError(
                f"unknown driver {name!r} for the {kind} agent: available drivers: {names}"
            )
        return driver

    def of_kind(self, kind: str) -> list[DriverType]:
        return [d for d in self._types.values() if d.kind == kind]

    def __iter__(self) -> Iterator[DriverType]:
        return iter(self._types.values())

    def __len__(self) -> int:
        return len(self._types)


def protocol(kind: str) -> type:
    """The protocol class the drivers of ``kind`` implement."""
    value = _resolve(PROTOCOLS[kind], "core")
    assert isinstance(value, type)
    return value


def _describe(entry_point: EntryPoint) -> str:
    dist = entry_point.dist
    where = f" from {dist.name} {dist.version}" if dist is not None else ""
    return f"plug-in entry point {entry_point.name!r} = {entry_point.value!r}{where}"
