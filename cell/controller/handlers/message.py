"""``message``: the operator's instruction, and what it changes in the cell (thesis 8.4)."""

from __future__ import annotations

from typing import cast

from cell.clients import DeviceError
from cell.controller.context import ControllerContext
from cell.geometry import Pose
from cell.tasks.handler import TaskStatus
from cell.tasks.message import MessageHandler
from cell.tasks.plant import SimAction


class ControllerMessageHandler(MessageHandler):
    """`cell.tasks.message.MessageHandler`, then the plant state the message leaves behind.

    Whether an operator did it on the real cell or the simulation carried it out, the
    controller then knows where the reflector is and what the chuck holds; a mounted
    drill or spindle is also declared to the robot controller as its tool (ABB tooldata).
    """

    def update(self) -> TaskStatus:
        try:
            status = super().update()
        except DeviceError as exc:
            context = cast(ControllerContext, self.context)
            context.fault(exc, self.index)
            self.error = f"the simulated cell could not carry out the instruction: {exc}"
            return TaskStatus.FAILED
        if status is TaskStatus.COMPLETED:
            try:
                for action in self.task.simulate:
                    apply_action(cast(ControllerContext, self.context), action)
            except DeviceError as exc:  # e.g. the robot refused the drill's tool load
                cast(ControllerContext, self.context).fault(exc, self.index)
                self.error = f"after the instruction: {exc}"
                return TaskStatus.FAILED
        return status


def apply_action(context: ControllerContext, action: SimAction) -> None:
    """What an instruction leaves behind: the plant state, and the tool's frame and load."""
    plant = context.plant
    if action.action == "mount-reflector":
        plant.reflector_on = action.body
    elif action.action == "mount-tool":
        tool = action.tool or "drill"
        plant.tool = tool
        cell = context.relations.cell
        spec = cell.spindle if tool == "spindle" else cell.drill
        tip = "T_capto_tcp" if tool == "spindle" else "T_capto_bushing"
        parts = [context.relations.find(name) for name in ("T_flange_chuck", "T_chuck_capto", tip)]
        T_flange_tip = Pose.identity()
        for part in parts:
            if part is None:
                return  # no tool frame known; the robot keeps its flange as the tool
            T_flange_tip = T_flange_tip @ part.pose
        mass_kg = spec.mass_kg if spec is not None else 0.0
        context.clients.robot.set_tool(tool, T_flange_tip, mass_kg=mass_kg)
        plant.payload_kg = mass_kg
    else:
        plant.tool = "none"
        context.clients.robot.set_tool("tool0", Pose.identity(), mass_kg=0.0)
        plant.payload_kg = 0.0
