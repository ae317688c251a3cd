"""Training a task: Task Tokens on a frozen BFM, or a baseline, with the shared PPO loop.

Methods: "task_tokens" (only the task encoder and the critic train), "finetune" (the same graph with
the whole BFM trainable) and "ppo" (an MLP actor from scratch); "jc_only" is the J.C.-only baseline (the
frozen BFM on the env's hand-made priors, nothing trained), available to evaluation only. The
settings come in two named configs: CPU-sized defaults that learn on a 2-core machine, and the
paper's (SPEC section 3). A run evaluates its deterministic policy on the 300-step eval env as it
trains, logs to CSV (and W&B on request), draws curves.png and checkpoints with the metadata that
`load_policy` needs to rebuild the actor.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import NamedTuple

import torch

from tasktokens.names import DEFAULT_ACTUATION, EVAL_METHODS, METHODS
from tasktokens.checkpoints import check_run_dir, recorded_actuation
from tasktokens.modules.frozen import load_slim_state_dict
from tasktokens.envs import make_env
from tasktokens.modules.actors import (make_critic, make_finetune_actor, make_jc_actor, make_mlp_actor,
                                       make_task_token_actor)
from tasktokens.modules.bfm import bfm_actuation, load_bfm
from tasktokens.modules.task_encoder import PAPER_HIDDEN
from tasktokens.objectives import make_ppo_loss
from tasktokens.training.distributed import is_leader
from tasktokens.training.plots import plot_runs
from tasktokens.training.ppo import PPOConfig, read_training_checkpoint, train_ppo
from tasktokens.training.task_eval import EVAL_ENVS, evaluate_task

EVAL_SEED_OFFSET = 10_000  # eval envs draw goals apart from the training envs
# What a run is: resuming a checkpoint that differs in one of these would continue another run (the
# BFM is checked by its hash when the actor loads).
RUN_IDENTITY = ("task", "method", "seed")
RUN_SETTINGS = ("priors", "encoder_hidden", "critic_hidden", "mlp_hidden", "bfm_log_std")


@dataclass(frozen=True)
class TaskTokensConfig:
    num_envs: int = 64
    priors: str = "jc"
    encoder_hidden: tuple[int, ...] = (256, 256)
    critic_hidden: tuple[int, ...] = (512, 512)
    mlp_hidden: tuple[int, ...] = (1024, 512)
    # Exploration noise of the BFM actors (task_tokens, finetune); None: the BFM's own sigma (-2.9).
    # The shipped BFM was distilled from noise-free rollouts: under its own sigma J.C.-only on
    # Direction keeps 5 of 96 envs up for 200 steps, under exp(-4) 51 (noise-free: 61).
    bfm_log_std: float | None = -4.0
    eval_envs: int = EVAL_ENVS
    eval_steps: int | None = None  # None: the eval env's 300-step episode
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(
        total_frames=5_000_000, frames_per_batch=64 * 32, epochs=4, minibatch=512, lr=1e-4, critic_lr=3e-4,
        grad_clip=50.0, critic_coeff=1.0))

    @staticmethod
    def paper() -> "TaskTokensConfig":
        """SPEC section 3: 1024 envs x 32 steps, 6 epochs, minibatch 4096, lr 2e-5 / 1e-4, clip 50, the
        BFM's own sigma."""
        ppo = PPOConfig(total_frames=120_000_000, frames_per_batch=1024 * 32, epochs=6, minibatch=4096, lr=2e-5,
                        critic_lr=1e-4, grad_clip=50.0, critic_coeff=1.0, eval_every_frames=5_000_000)
        return TaskTokensConfig(num_envs=1024, encoder_hidden=PAPER_HIDDEN, critic_hidden=(1024, 1024, 1024),
                                bfm_log_std=None, eval_envs=1024, ppo=ppo)


def env_priors(method: str, priors: str) -> str:
    """The prior inputs a method's env emits: none for the MLP baseline, which has no BFM to read them."""
    return "none" if method == "ppo" else priors


def build_actor(method: str, env, config: TaskTokensConfig, bfm_path: str | Path | None = None):
    """The actor of `method` on `env` (a fresh task encoder / MLP; the BFM from bfm_path or the shipped one)."""
    if method not in EVAL_METHODS:
        raise ValueError(f"method must be one of {EVAL_METHODS}, got {method!r}")
    if method == "ppo":
        return make_mlp_actor(env, config.mlp_hidden)
    bfm = load_bfm(bfm_path, frozen=method != "finetune")
    if method == "jc_only":
        return make_jc_actor(env, bfm)
    build = make_task_token_actor if method == "task_tokens" else make_finetune_actor
    return build(env, bfm, config.encoder_hidden, log_std=config.bfm_log_std)


def make_networks(method: str, env, config: TaskTokensConfig, bfm_path: str | Path | None = None, seed: int = 0,
                  device: str | torch.device = "cpu"):
    """(actor, critic) of a run on `device`, initialised from its seed: torch's own generator starts
    from a random seed in every process, so without this no two runs, and no two seeds, would be
    comparable (the weights are drawn on the CPU, then moved: the same seed gives the same networks
    on any device)."""
    torch.manual_seed(seed)
    return build_actor(method, env, config, bfm_path).to(device), make_critic(env, config.critic_hidden).to(device)


def make_eval_env(task: str, method: str, priors: str, num_envs: int = EVAL_ENVS, seed: int = 0,
                  steps: int | None = None, transforms=(), actuation: str = DEFAULT_ACTUATION):
    """The paper's evaluation env (make_env(eval=True): 300-step episodes, no fall termination, the
    episode ends at a terminal success), with optional physics transforms, on the policy's actuation."""
    env = make_env(task, num_envs, seed=seed + EVAL_SEED_OFFSET, eval=True, priors=env_priors(method, priors),
                   max_episode_steps=steps, actuation=actuation)
    for transform in transforms:
        env = env.append_transform(transform)
    return env


def train_task(task: str, method: str, run_dir: str | Path, config: TaskTokensConfig = TaskTokensConfig(),
               bfm_path: str | Path | None = None, seed: int = 0, resume: bool = True, progress: bool = True,
               wandb: bool = False, collector_workers: int = 1, device: str | torch.device = "cpu") -> dict:
    """Train `method` on `task`; returns the PPO loop's last statistics (with the last evaluation).
    `collector_workers` > 1 steps the envs in that many processes, each an equal share of them.
    `device` holds the networks and runs the update (a GPU); the envs stay on the CPU (MuJoCo).
    Every method, PPO from scratch too, runs on the BFM's actuation, so that one BFM's table row
    compares the methods on one humanoid."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    run_dir = Path(run_dir)
    metadata = {"task": task, "method": method, "seed": seed, "bfm": str(bfm_path) if bfm_path else None,
                "tasktokens_config": {k: v for k, v in asdict(config).items() if k != "ppo"}}
    check_run_dir(run_dir)  # before anything is built: a refusal costs no BFM load and leaves no W&B run behind
    if resume:
        check_resumable(run_dir / "checkpoint.pt", metadata)
    if collector_workers < 1 or config.num_envs % collector_workers:
        raise ValueError(f"collector_workers ({collector_workers}) must be >= 1 and divide the env count "
                         f"({config.num_envs})")
    actuation = bfm_actuation(bfm_path)
    env = make_env(task, config.num_envs, seed=seed, priors=env_priors(method, config.priors), actuation=actuation)
    env_factory = partial(make_env, task, config.num_envs // collector_workers, seed=seed,
                          priors=env_priors(method, config.priors), actuation=actuation)
    actor, critic = make_networks(method, env, config, bfm_path, seed, device)
    eval_env = make_eval_env(task, method, config.priors, config.eval_envs, seed, config.eval_steps,
                             actuation=actuation)
    loss = make_ppo_loss(actor, critic, **config.ppo.loss_settings())
    loggers = ()
    if wandb and is_leader():
        from tasktokens.training.loggers import make_wandb_logger

        loggers = (make_wandb_logger(run_dir, f"{task}_{method}_s{seed}"),)
    try:
        result = train_ppo(env, actor, critic, replace(config.ppo, seed=seed), run_dir, resume=resume,
                           progress=progress, loss=loss,
                           evaluate=lambda: evaluate_task(actor, eval_env, seed=seed + EVAL_SEED_OFFSET),
                           loggers=loggers, metadata=metadata, env_factory=env_factory,
                           collector_workers=collector_workers)
    finally:  # a stopped run (SIGTERM, Ctrl-C) gets its curves too; one that never logged has none
        for logger in loggers:
            logger.experiment.finish()
        if is_leader() and (run_dir / "ppo" / "scalars").is_dir():
            plot_runs({method: run_dir}, run_dir / "curves.png", title=f"{task}: {method}")
    return result


def _saved_config(metadata: dict) -> dict:
    """The TaskTokensConfig fields (less ppo) a checkpoint's metadata holds, lists back to tuples."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in metadata["tasktokens_config"].items()}


def _read_task_checkpoint(checkpoint: str | Path) -> dict:
    record = read_training_checkpoint(checkpoint)
    if "task" not in (record.get("metadata") or {}):
        raise ValueError(f"{checkpoint} is not a task checkpoint of `tasktokens train` (no task metadata)")
    return record


def check_resumable(checkpoint: Path, metadata: dict) -> None:
    """Refuse to resume `checkpoint` into a run with another task, method, seed, network shape or
    exploration noise."""
    if not checkpoint.exists():
        return
    try:
        old = _read_task_checkpoint(checkpoint)["metadata"]
    except ValueError as e:
        raise ValueError(f"{e}; pass restart (--restart) or another run directory") from None

    def describe(meta: dict) -> dict:
        config = _saved_config(meta)
        return {**{k: meta.get(k) for k in RUN_IDENTITY}, **{k: config.get(k) for k in RUN_SETTINGS}}

    before, now = describe(old), describe(metadata)
    differ = {k: (before[k], now[k]) for k in before if before[k] != now[k]}
    if "ppo" in (before["method"], now["method"]):
        differ.pop("bfm_log_std", None)  # the MLP baseline samples with its own sigma
    if differ:
        changes = ", ".join(f"{k}: {a!r} there, {b!r} here" for k, (a, b) in differ.items())
        raise ValueError(f"{checkpoint} belongs to another run ({changes}); pass restart (--restart) "
                         f"or another run directory")


def load_policy(checkpoint: str | Path, bfm_path: str | Path | None = None):
    """(actor, metadata) from a `train_task` checkpoint; the BFM from bfm_path, else the one it was
    trained with, else the shipped one (refused when its hash differs from the checkpoint's).
    metadata["actuation"] is the humanoid's it was trained on."""
    record = _read_task_checkpoint(checkpoint)
    metadata = {**record["metadata"], "actuation": recorded_actuation(record)}
    config = TaskTokensConfig(**_saved_config(metadata))
    env = make_env(metadata["task"], 1, priors=env_priors(metadata["method"], config.priors),
                   actuation=metadata["actuation"])
    actor = build_actor(metadata["method"], env, config, bfm_path or metadata["bfm"])
    load_slim_state_dict(actor, record["actor"], record.get("bfm_hashes", []))
    actor.eval()
    return actor, {**metadata, "frames": record["frames"]}


class EvalPolicy(NamedTuple):
    """A policy and what `make_eval_env` needs to evaluate it: its task, method, prior inputs and actuation."""

    actor: torch.nn.Module
    task: str
    method: str
    priors: str
    actuation: str

    def eval_env(self, num_envs: int = EVAL_ENVS, seed: int = 0, steps: int | None = None, transforms=(),
                 priors: str | None = None):
        """make_eval_env for this policy (`priors` overrides its own, e.g. to add text to J.C.)."""
        return make_eval_env(self.task, self.method, priors or self.priors, num_envs, seed, steps, transforms,
                             self.actuation)


def load_eval_policy(checkpoint: str | Path | None, jc_task: str | None = None,
                     bfm_path: str | Path | None = None) -> EvalPolicy:
    """The EvalPolicy of a `train_task` checkpoint or, with jc_task instead, of the J.C.-only
    baseline on that task (the BFM of bfm_path, else the shipped one): any method evaluated alike."""
    if (checkpoint is None) == (jc_task is None):
        raise ValueError("give a checkpoint or a jc_task, not both or neither")
    if jc_task is not None:
        actuation = bfm_actuation(bfm_path)
        env = make_env(jc_task, 1, priors="jc", actuation=actuation)
        return EvalPolicy(build_actor("jc_only", env, TaskTokensConfig(), bfm_path), jc_task, "jc_only", "jc",
                          actuation)
    actor, metadata = load_policy(checkpoint, bfm_path)
    priors = metadata["tasktokens_config"]["priors"]
    return EvalPolicy(actor, metadata["task"], metadata["method"], env_priors(metadata["method"], priors),
                      metadata["actuation"])
