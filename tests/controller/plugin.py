"""A plug-in task type for the tests: counts ticks, in its own namespace (thesis 9.1)."""

from __future__ import annotations

from pydantic import Field

from cell.tasks import TaskHandler, TaskModel, TaskStatus, TaskType


class CountTask(TaskModel):
    NAMESPACE = "urn:test:cell-tasks:1"
    ELEMENT = "count"

    to: int = Field(3, ge=1)


class CountHandler(TaskHandler[CountTask]):
    def update(self) -> TaskStatus:
        self.iterations = (self.iterations or 0) + 1
        return TaskStatus.COMPLETED if self.iterations >= self.task.to else TaskStatus.RUNNING


TASK_TYPES = [TaskType(CountTask, CountHandler)]
