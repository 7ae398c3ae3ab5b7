"""What the task models and their checks share about the plant: the robot's reflector
mounts and the operator's actions that the simulated cell carries out."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from cell.tasks.fields import BodyName

__all__ = ["ROBOT_MOUNTS", "SimAction", "SimActionName"]

ROBOT_MOUNTS = ("c1", "c2")

SimActionName = Literal["mount-reflector", "mount-tool", "unmount-tool"]


class SimAction(BaseModel):
    """What the operator is asked to do, as the simulated cell carries it out.

    ``mount-reflector`` puts the reflector on ``body`` (c1, c2, a module or the
    drill frame); ``mount-tool`` puts ``tool`` in the chuck; ``unmount-tool``
    empties the chuck. On a real cell the operator does it and acknowledges.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    action: SimActionName
    body: BodyName | None = None
    tool: Literal["drill", "spindle"] | None = None
    sourceline: int = Field(0, ge=0)
