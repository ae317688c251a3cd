"""Tasks for HumanoidEnv, one file each, looked up by name in TASKS."""

from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.upright import UprightTask

TASKS: dict[str, type[Task]] = {UprightTask.name: UprightTask}

__all__ = ["StepContext", "Task", "TASKS", "UprightTask"]
