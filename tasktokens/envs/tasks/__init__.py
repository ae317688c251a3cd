"""Tasks for HumanoidEnv, one file each, looked up by name in TASKS."""

from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.direction import DirectionTask
from tasktokens.envs.tasks.long_jump import LongJumpTask
from tasktokens.envs.tasks.reach import ReachTask
from tasktokens.envs.tasks.steering import SteeringTask
from tasktokens.envs.tasks.strike import StrikeTask
from tasktokens.envs.tasks.tracking import TrackingTask
from tasktokens.envs.tasks.upright import UprightTask

TASKS: dict[str, type[Task]] = {
    t.name: t for t in (UprightTask, TrackingTask, DirectionTask, SteeringTask, ReachTask, StrikeTask, LongJumpTask)
}

__all__ = ["StepContext", "Task", "TASKS", "DirectionTask", "LongJumpTask", "ReachTask", "SteeringTask", "StrikeTask",
           "TrackingTask", "UprightTask"]
