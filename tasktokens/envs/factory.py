"""make_env: the ready-to-train env a user expects, from a task name."""

from __future__ import annotations

import torch
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

from tasktokens.envs.humanoid import HumanoidEnv
from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.tasks import TASKS, Task

TRAIN_EPISODE_STEPS = 1000
EVAL_EPISODE_STEPS = 300


def make_env(task: str | Task = "upright", num_envs: int = 1, *, seed: int | None = None,
             device: str | torch.device = "cpu", eval: bool = False, max_episode_steps: int | None = None,
             priors: str = "none", reset_mode: str = "motion", motion: MotionLibrary | None = None,
             **env_kwargs) -> TransformedEnv:
    """A HumanoidEnv for `task`, with StepCounter (step_count) and RewardSum (episode_reward).

    The env truncates episodes itself at max_episode_steps, so that tasks can close their
    success windows at the episode's last step.

    Args:
        task: a task name (one of tasktokens.envs.tasks.TASKS) or a Task object.
        num_envs: simulations in the batch.
        seed: seeds the env's generator (resets, goals, physics perturbations).
        eval: the paper's evaluation setting: 300-step episodes, no termination on falls (a fall
            then fails the success windows) and termination on a terminal success (Strike's box
            down); training uses 1000-step episodes.
        max_episode_steps: overrides the episode length (30 Hz steps).
        priors: "none", "jc", "text" or "jc+text": which prior tokens' raw inputs the env emits.
        reset_mode: "motion" (reference-state init from the MotionLibrary) or "stand".
        env_kwargs: passed to HumanoidEnv (random_heading, fall_height, nthread, ...).
    """
    if isinstance(task, str):
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
        task = TASKS[task]()
    if max_episode_steps is None:
        max_episode_steps = EVAL_EPISODE_STEPS if eval else TRAIN_EPISODE_STEPS
    env_kwargs.setdefault("terminate_on_fall", not eval)
    env_kwargs.setdefault("success_termination", eval)
    env = HumanoidEnv(task, num_envs, reset_mode=reset_mode, motion=motion, seed=seed, device=device,
                      max_episode_steps=max_episode_steps, priors=priors, **env_kwargs)
    return TransformedEnv(env, Compose(StepCounter(), RewardSum()))
