"""What keeps a run from starting: the e-stop, the PLC's bus, a faulted robot."""

from __future__ import annotations

from dataclasses import dataclass, field

from cell.clients.errors import DeviceLost
from cell.controller.readiness import readiness_problems
from cell.pose_model import PoseModel
from cell.protocol import EStop, ProcessImage, RobotState

OP = {"tracker": "OP", "robot": "OP", "io": "OP"}


@dataclass
class Plc:
    image_: ProcessImage = field(
        default_factory=lambda: ProcessImage(
            seq=1, t_s=0.0, slaves=OP, working_counter=6, expected_working_counter=6
        )
    )
    estop_: EStop | None = None
    device: str = "plc/p1"

    def image(self) -> ProcessImage:
        return self.image_

    def estop(self) -> EStop | None:
        return self.estop_


@dataclass
class Robot:
    fault: str | None = None
    lost: bool = False
    device: str = "robot/r1"

    def state(self) -> RobotState:
        if self.lost:
            raise DeviceLost(self.device, "lost", "its liveliness token vanished")
        return RobotState(
            seq=1,
            t_s=0.0,
            T_base_flange=PoseModel(position_m=(1.0, 0.0, 1.0)),
            joints_rad=(0.0,) * 6,
            moving=False,
            settled=True,
            fault=self.fault,
        )


@dataclass
class Clients:
    plc: Plc = field(default_factory=Plc)
    robot: Robot = field(default_factory=Robot)


def test_a_cell_in_order_is_ready() -> None:
    assert readiness_problems(Clients()) == []


def test_the_estop_says_who_raised_it_and_how_to_clear_it() -> None:
    plc = Plc(estop_=EStop(active=True, source="operator", reason="guard door open"))
    [problem] = readiness_problems(Clients(plc=plc))
    assert problem == (
        "the cell's e-stop is active (operator: guard door open): make the cell safe, then "
        "reset it at the PLC (`cell estop --reset` on the PLC's host)"
    )


def test_a_bus_out_of_operation_and_a_faulted_robot_are_both_said() -> None:
    slaves = dict(OP, robot="SAFEOP")
    image = ProcessImage(
        seq=1, t_s=0.0, slaves=slaves, working_counter=4, expected_working_counter=6
    )
    problems = readiness_problems(Clients(Plc(image_=image), Robot(fault="motor overheated")))
    assert problems == [
        "plc/p1: its EtherCAT bus is not operational (robot in SAFEOP), so it gives the robot "
        "no enable: check the cabling and the slaves",
        "robot/r1 is faulted: motor overheated: reset it on its controller",
    ]


def test_a_device_that_cannot_be_read_is_a_problem() -> None:
    assert readiness_problems(Clients(robot=Robot(lost=True))) == [
        "robot/r1: its liveliness token vanished"
    ]
