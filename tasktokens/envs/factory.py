"""make_env: the ready-to-train env a user expects, from a task name."""

from __future__ import annotations

import torch
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

from tasktokens.envs.humanoid import HumanoidEnv
from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.tasks import TASKS, Task

TRAIN_EPISODE_STEPS = 1000


def make_env(task: str | Task = "upright", num_envs: int = 1, *, seed: int | None = None,
             device: str | torch.device = "cpu", max_episode_steps: int = TRAIN_EPISODE_STEPS,
             reset_mode: str = "motion", motion: MotionLibrary | None = None,
             **env_kwargs) -> TransformedEnv:
    """A HumanoidEnv for `task` with StepCounter (time-limit truncation) and RewardSum.

    Args:
        task: a task name (one of tasktokens.envs.tasks.TASKS) or a Task object.
        num_envs: simulations in the batch.
        seed: seeds the env's generator (resets, goals, physics perturbations).
        max_episode_steps: episodes are truncated after this many 30 Hz steps.
        reset_mode: "motion" (reference-state init from the MotionLibrary) or "stand".
        env_kwargs: passed to HumanoidEnv (random_heading, fall_height, nthread, ...).
    """
    if isinstance(task, str):
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
        task = TASKS[task]()
    if not isinstance(max_episode_steps, int) or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
    env = HumanoidEnv(task, num_envs, reset_mode=reset_mode, motion=motion, seed=seed, device=device, **env_kwargs)
    return TransformedEnv(env, Compose(StepCounter(max_steps=max_episode_steps), RewardSum()))
