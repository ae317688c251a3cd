"""Training a task: Task Tokens on a frozen BFM, or a baseline, with the shared PPO loop.

Methods: "task_tokens" (only the task encoder and the critic train), "finetune" (the same graph with
the whole BFM trainable) and "ppo" (an MLP actor from scratch). The settings come in two named
configs: CPU-sized defaults that learn on a 2-core machine, and the paper's (SPEC section 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from tasktokens.envs import make_env
from tasktokens.modules.actors import make_critic, make_finetune_actor, make_mlp_actor, make_task_token_actor
from tasktokens.modules.bfm import load_bfm
from tasktokens.objectives import make_ppo_loss
from tasktokens.training.ppo import PPOConfig, train_ppo

METHODS = ("task_tokens", "finetune", "ppo")


@dataclass(frozen=True)
class TaskTokensConfig:
    num_envs: int = 64
    priors: str = "jc"
    encoder_hidden: tuple[int, ...] = (256, 256)
    critic_hidden: tuple[int, ...] = (512, 512)
    mlp_hidden: tuple[int, ...] = (1024, 512)
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(
        total_frames=5_000_000, frames_per_batch=64 * 32, epochs=4, minibatch=512, lr=1e-4, critic_lr=3e-4,
        grad_clip=50.0))

    @staticmethod
    def paper() -> "TaskTokensConfig":
        """SPEC section 3: 1024 envs x 32 steps, 6 epochs, minibatch 4096, lr 2e-5 / 1e-4, clip 50."""
        return TaskTokensConfig(num_envs=1024, encoder_hidden=(512, 512, 512), critic_hidden=(1024, 1024, 1024),
                                ppo=PPOConfig(total_frames=120_000_000, frames_per_batch=1024 * 32, epochs=6,
                                              minibatch=4096, lr=2e-5, critic_lr=1e-4, grad_clip=50.0))


def train_task(task: str, method: str, run_dir: str | Path, config: TaskTokensConfig = TaskTokensConfig(),
               bfm_path: str | Path | None = None, seed: int = 0, resume: bool = True, progress: bool = True) -> dict:
    """Train `method` on `task`; returns the PPO loop's last statistics."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    env = make_env(task, config.num_envs, seed=seed, priors=config.priors if method != "ppo" else "none")
    if method == "ppo":
        actor = make_mlp_actor(env, config.mlp_hidden)
    else:
        bfm = load_bfm(bfm_path, frozen=method == "task_tokens")
        build = make_task_token_actor if method == "task_tokens" else make_finetune_actor
        actor = build(env, bfm, config.encoder_hidden)
    critic = make_critic(env, config.critic_hidden)
    ppo = replace(config.ppo, seed=seed)
    return train_ppo(env, actor, critic, ppo, run_dir, resume=resume, progress=progress,
                     loss=make_ppo_loss(actor, critic))
