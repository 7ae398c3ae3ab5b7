"""The static half of the drivers' conformance: every shipped driver as its kind's protocol.

A type checker reads this module (tests/drivers/test_conformance.py runs mypy on it): a
driver that stops implementing its protocol (a method missing, a parameter renamed, a
return type changed) fails the check. The behavioural half is the conformance test. A
plug-in package can write the same few lines for its own drivers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from devices.module.driver import ModuleDriver
    from devices.module.sim_driver import SimModuleDriver
    from devices.plc.ads import AdsPlcDriver
    from devices.plc.driver import PlcDriver
    from devices.plc.sim_driver import SimPlcDriver
    from devices.robot.driver import PathDriver, RealtimeRobotDriver, RobotDriver
    from devices.robot.egm import EgmDriver
    from devices.robot.rsi import RsiDriver
    from devices.robot.sim_driver import SimRobotDriver
    from devices.tracker.driver import TrackerDriver
    from devices.tracker.sim_driver import SimTrackerDriver

    def robot_drivers(sim: SimRobotDriver, rsi: RsiDriver, egm: EgmDriver) -> list[RobotDriver]:
        return [sim, rsi, egm]

    def realtime_robot_drivers(
        sim: SimRobotDriver, rsi: RsiDriver, egm: EgmDriver
    ) -> list[RealtimeRobotDriver]:
        return [sim, rsi, egm]

    def path_drivers(sim: SimRobotDriver, rsi: RsiDriver, egm: EgmDriver) -> list[PathDriver]:
        return [sim, rsi, egm]

    def tracker_drivers(sim: SimTrackerDriver) -> list[TrackerDriver]:
        return [sim]

    def plc_drivers(sim: SimPlcDriver, ads: AdsPlcDriver) -> list[PlcDriver]:
        return [sim, ads]

    def module_drivers(sim: SimModuleDriver) -> list[ModuleDriver]:
        return [sim]
