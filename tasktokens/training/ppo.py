"""PPO with torchrl, top to bottom: Collector -> GAE -> replay buffer minibatches -> ClipPPOLoss -> Adam.

Input normalisers (RunningNorm) move only between iterations, from the batch just used: during
collection and the PPO epochs the networks run in eval mode, so the policy that collected the data
is exactly the one whose log-probs the first minibatch compares against (ratio 1 at the start).

Given an `evaluate` callable, the loop evaluates before training, every `eval_every_frames` and
at the end, and logs its figures as eval_<name>. Scalars go to a torchrl CSVLogger in the run
directory and to any extra torchrl loggers (WandbLogger, ...).

Resumable: a checkpoint (networks, optimiser, env state, frame count, config, caller metadata) is written
atomically every few minutes and at the end; `resume=True` continues from it with the frame count
it had. Checkpoints are slim: a frozen BFM inside the actor is not stored, only its content hash,
and resuming against a different BFM is refused.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.objectives import ClipPPOLoss
from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger
from tqdm import tqdm

from tasktokens import keys
from tasktokens.training import module_device, require_at_least
from tasktokens.training.distributed import (RANK_SEED_STRIDE, average_gradients, broadcast_module, gather_batch,
                                             is_leader, world)
from tasktokens.training.loggers import drop_rows_after
from tasktokens.checkpoints import (atomic_save, check_actuation, env_actuation, env_state_dict, load_checkpoint,
                                    load_env_state_dict, run_dir_lock, save_at_exit)
from tasktokens.modules.frozen import bfm_hashes, load_slim_state_dict, slim_state_dict
from tasktokens.modules.normalized_mlp import NormalizedValue
from tasktokens.objectives.ppo import make_gae, make_ppo_loss


@dataclass
class PPOConfig:
    total_frames: int = 1_000_000
    frames_per_batch: int = 2048  # num_envs x steps per rollout
    epochs: int = 4
    minibatch: int = 512
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    critic_coeff: float = 1.0
    clip_value: float | None = 0.2  # the critic's clip radius (in normalised units with value normalisation)
    bounds_coeff: float = 10.0  # the bounds loss on the action mean (objectives/ppo.py)
    lr: float = 3e-4  # the actor's
    critic_lr: float | None = None  # None: the actor's
    grad_clip: float = 1.0
    checkpoint_minutes: float = 3.0
    eval_every_frames: int = 250_000
    seed: int = 0

    @staticmethod
    def expert(**fields) -> "PPOConfig":
        """The tracking experts' PPO (stage 1): plain clipped PPO, the critic unclipped at weight
        0.5 and no bounds term (an expert's mean is the reference action plus a residual, and may
        leave [-1, 1])."""
        return PPOConfig(**{"critic_coeff": 0.5, "clip_value": None, "bounds_coeff": 0.0, **fields})

    def loss_settings(self) -> dict:
        """The PPO loss this config trains with (make_ppo_loss's keywords): one source for every run."""
        return {"clip_epsilon": self.clip_epsilon, "critic_coeff": self.critic_coeff, "clip_value": self.clip_value,
                "bounds_coeff": self.bounds_coeff}

    def __post_init__(self) -> None:
        require_at_least(self, ("total_frames", "frames_per_batch", "epochs", "minibatch", "eval_every_frames"))
        for name in ("lr", "critic_lr"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"PPOConfig.{name} must be a positive, finite learning rate, got {value}")
        if not (math.isfinite(self.bounds_coeff) and self.bounds_coeff >= 0):
            raise ValueError(f"PPOConfig.bounds_coeff must be finite and >= 0, got {self.bounds_coeff}")
        if self.minibatch > self.frames_per_batch:
            raise ValueError(f"minibatch ({self.minibatch}) must not exceed frames_per_batch ({self.frames_per_batch})")


@torch.no_grad()
def _refresh_normalizers(modules, data: TensorDictBase, value_norm: NormalizedValue | None) -> None:
    """One training-mode pass over the batch, which updates the running input statistics only;
    and the value-target statistics of the loss's value normaliser."""
    flat = data.reshape(-1)
    for module in modules:
        module.train()
        module(flat.clone())
        module.eval()
    if value_norm is not None:
        value_norm.update_targets(flat.get(keys.VALUE_TARGET))


def _episode_stats(data: TensorDictBase) -> dict[str, float]:
    done = data["next", keys.DONE].squeeze(-1)
    stats = {"reward_per_step": float(data["next", keys.REWARD].mean())}
    if done.any():
        stats["episode_reward"] = float(data["next", keys.EPISODE_REWARD][done].mean())
        stats["episode_length"] = float(data["next", keys.STEP_COUNT][done].float().mean())
        # the share of finished episodes whose last step is a fall: with fall termination (training's
        # default), the episodes that ended by a fall. HumanoidEnv's flag; other envs may not have it.
        if keys.FALLEN in data["next"].keys():
            stats["episode_fall"] = float(data["next", keys.FALLEN].squeeze(-1)[done].float().mean())
    valid = data["next", keys.SUCCESS_VALID]
    if valid.any():
        stats["success"] = float(data["next", keys.SUCCESS][valid].float().mean())
    return stats


def minibatch_buffer(config: PPOConfig, device: str | torch.device = "cpu") -> TensorDictReplayBuffer:
    """One collected batch, served as minibatches without replacement, stored on `device`."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(config.frames_per_batch, device=device),
                                  sampler=SamplerWithoutReplacement(), batch_size=config.minibatch)


def ppo_update(data: TensorDictBase, gae, loss, optimizer: torch.optim.Optimizer,
               buffer: TensorDictReplayBuffer, config: PPOConfig) -> TensorDictBase:
    """GAE on a collected batch, then `config.epochs` passes over it in minibatches: the sum of every
    "loss_*" term, gradients clipped to `config.grad_clip`, an optimiser step. Returns the last losses."""
    with torch.no_grad():
        gae(data)
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for _ in range(config.epochs):
        buffer.extend(data.reshape(-1))
        for batch in buffer:
            losses = loss(batch)
            total = sum(v for k, v in losses.items() if k.startswith("loss_"))
            optimizer.zero_grad()
            total.backward()
            average_gradients(params)  # over torchrun's ranks; nothing in one process
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
            optimizer.step()
    return losses


CHECKPOINT_FORMAT = 2  # the train_ppo checkpoint layout this code writes and reads


def read_training_checkpoint(path: str | Path) -> dict:
    """A train_ppo checkpoint, in this code's format (CHECKPOINT_FORMAT); the one place that knows
    the older ones. Format 0 (no "format" entry: the committed reference runs and experts, written
    before 2026-12-20) lacked "env" where it had no env state and, in a task checkpoint, the
    bfm_log_std setting where PPO sampled with the BFM's own sigma; both are filled in. Formats 0
    and 1 (before 2026-12-21) lacked "seconds", the run's training wall time over all its
    sessions: None, unknown. A newer format is refused."""
    record = load_checkpoint(path)
    version = record.get("format", 0)
    if version > CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is a checkpoint of format {version}; this tasktokens reads format "
                         f"{CHECKPOINT_FORMAT} and older: upgrade tasktokens")
    if version == 0:
        record = {**record, "env": record.get("env")}
        task_config = (record.get("metadata") or {}).get("tasktokens_config")
        if task_config is not None:
            task_config.setdefault("bfm_log_std", None)
    if version < 2:
        record = {**record, "seconds": None}
    return {**record, "format": CHECKPOINT_FORMAT}


# What a policy needs to act, be evaluated and be traced to its run: a train_ppo checkpoint less
# the critic, Adam's moments and the env state, which only resuming the training needs.
POLICY_ENTRIES = ("format", "actor", "bfm_hashes", "frames", "config", "stats", "metadata", "seconds")


def export_policy(checkpoint: str | Path, out: str | Path) -> Path:
    """Write `checkpoint`'s policy alone to `out` (a frozen BFM stays out, by its hash, as in the
    checkpoint): evaluation, sweeps and renders load it as they load the checkpoint, and a new
    expert can start from it (`--init`, with a fresh critic); training cannot resume from it."""
    record = read_training_checkpoint(checkpoint)
    if "actor" not in record:
        raise ValueError(f"{checkpoint} holds no policy (no actor: a BFM or a distillation state?); export a "
                         "`tasktokens train` or `pretrain-expert` checkpoint")
    if Path(out).resolve() == Path(checkpoint).resolve():
        raise ValueError(f"exporting {checkpoint} onto itself would drop its training state; give another path")
    atomic_save({k: record[k] for k in POLICY_ENTRIES if k in record} | {"policy_only": True}, out)
    return Path(out)


def _resume(checkpoint: Path, env, actor, critic, optimizer: torch.optim.Optimizer) -> tuple[int, dict, float | None]:
    """Load a checkpoint into the env's state (a task's curriculum, a transform's statistics), the
    networks and Adam's moments; returns its frame count, last statistics and training seconds so
    far (None: unknown). The learning rates stay the config's (Adam's saved state would restore the old ones)."""
    record = read_training_checkpoint(checkpoint)
    if record.get("policy_only"):
        raise ValueError(f"{checkpoint} is a policy export (export_policy): it holds no critic, optimiser or env "
                         "state to resume from; resume from the run's own checkpoint.pt, or restart (--restart)")
    check_actuation(record, env, checkpoint)
    try:
        load_slim_state_dict(actor, record["actor"], record.get("bfm_hashes", []))
        critic.load_state_dict(record["critic"])
    except RuntimeError as e:  # missing keys or other shapes: not this network's checkpoint
        raise ValueError(f"{checkpoint} does not fit these networks ({str(e).splitlines()[0]} ...); "
                         f"restart (--restart) or use another run directory") from None
    if record["env"] is not None:  # None: collected by worker processes
        load_env_state_dict(env, record["env"], checkpoint)
    lrs = [group["lr"] for group in optimizer.param_groups]
    try:
        optimizer.load_state_dict(record["optimizer"])
    except ValueError as e:
        raise ValueError(f"{checkpoint}'s optimiser state does not fit these networks ({e}); restart (--restart) "
                         f"or use another run directory") from None
    for group, lr in zip(optimizer.param_groups, lrs):
        group["lr"] = lr
    return record["frames"], record.get("stats", {}), record["seconds"]


def whole_batches(frames: int, frames_per_batch: int) -> int:
    """`frames` rounded up to whole batches: what the collector will deliver."""
    return -(-frames // frames_per_batch) * frames_per_batch


def progress_bar(total: int, initial: int, enabled: bool) -> tqdm:
    """A frames bar; in a log file (not a terminal) it writes a line every 30 s, not every update."""
    interactive = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, disable=not enabled, unit="frames", unit_scale=False,
                mininterval=0.5 if interactive else 30.0, dynamic_ncols=interactive)


def make_collector(env, actor, frames_per_batch: int, total_frames: int,
                   env_factory: Callable[[], EnvBase] | None = None, workers: int = 1):
    """torchrl's Collector stepping `env` in this process, or with `workers` > 1 its
    MultiSyncCollector: each worker process steps its own `env_factory()` batch (a share of the
    envs) with a copy of the policy whose weights follow the trained ones, and the batches are
    joined along the env dimension, so the update sees the same [envs, steps] layout either way.
    The workers copy the policy in the mode it has now: put it in eval mode first, or its
    normalisers move inside the workers with every step."""
    if workers < 1:
        raise ValueError(f"collector workers must be >= 1, got {workers}")
    devices = {"policy_device": module_device(actor), "env_device": env.device, "storing_device": module_device(actor)}
    if workers == 1:
        return Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=total_frames,
                         auto_register_policy_transforms=False, **devices)  # feed-forward: no InitTracker
    if env_factory is None:
        raise ValueError("collector workers > 1 need an env_factory: each worker process builds its own envs")
    return MultiSyncCollector([env_factory] * workers, actor, frames_per_batch=frames_per_batch,
                              total_frames=total_frames, cat_results=0, use_buffers=True,
                              auto_register_policy_transforms=False, **devices)


def train_ppo(env, actor, critic, config: PPOConfig, run_dir: str | Path, resume: bool = True,
              progress: bool = True, loss: ClipPPOLoss | None = None,
              evaluate: Callable[[], dict[str, float]] | None = None, loggers: Sequence[Logger] = (),
              metadata: dict | None = None, env_factory: Callable[[], EnvBase] | None = None,
              collector_workers: int = 1) -> dict:
    """Train actor and critic on env; returns the last logged statistics, frames, seconds (this
    call's) and run_seconds (the run's training wall time over all its sessions; None when a
    checkpoint from before it was recorded was resumed).

    With `collector_workers` > 1 the rollouts come from that many processes, each stepping an
    `env_factory()` batch (make_collector); `env` then serves for specs only, and the checkpoint
    holds no env state (each resumed worker is seeded afresh from the frame count).

    `loss` defaults to make_ppo_loss with the config's loss settings (PPOConfig.loss_settings: the
    one source of them); every "loss_*" entry it returns is summed. The checkpoint's metadata names
    the env's actuation, and resuming on an env of another is refused. Only parameters that require grad are
    optimised (a frozen BFM's are not), the actor's and the critic's at their own learning rates.
    The update runs where the actor's parameters are (build the loss after moving the networks);
    the collector hands the env's CPU tensors to that device and stores the batch there.
    The run directory is held for the whole run: a second trainer on it is refused.

    Under torchrun (training/distributed.py) each rank collects `config.frames_per_batch` frames a
    batch from its own envs, and the minibatch is shared out (`config.minibatch / ranks` each): the
    run is the one-process run with the ranks' envs together, its frame counts global; rank 0
    evaluates, logs and writes the checkpoint, and every rank resumes from it.
    """
    actuation = env_actuation(env)
    metadata = {**({"actuation": actuation} if actuation else {}), **(metadata or {})}  # loaders refuse another
    with run_dir_lock(run_dir) if is_leader() else nullcontext():
        return _train_ppo(env, actor, critic, config, Path(run_dir), resume, progress, loss, evaluate, loggers,
                          metadata, env_factory, collector_workers)


def _train_ppo(env, actor, critic, config: PPOConfig, run_dir: Path, resume: bool, progress: bool,
               loss: ClipPPOLoss | None, evaluate: Callable[[], dict[str, float]] | None,
               loggers: Sequence[Logger], metadata: dict | None, env_factory: Callable[[], EnvBase] | None,
               collector_workers: int) -> dict:
    checkpoint = run_dir / "checkpoint.pt"
    if loss is None:
        loss = make_ppo_loss(actor, critic, **config.loss_settings())
    groups = [{"params": [p for p in m.parameters() if p.requires_grad], "lr": lr}
              for m, lr in ((actor, config.lr), (critic, config.critic_lr or config.lr))]
    optimizer = torch.optim.Adam(groups)
    rank, ranks = world()
    if config.minibatch % ranks:
        raise ValueError(f"minibatch ({config.minibatch}) must be a multiple of the ranks ({ranks})")
    leader, seed = rank == 0, config.seed + rank * RANK_SEED_STRIDE
    num_envs = env.batch_size.numel()
    if config.frames_per_batch % num_envs:
        raise ValueError(f"frames_per_batch ({config.frames_per_batch}) must be a multiple of the env count "
                         f"({num_envs}): torchrl's Collector would round the batch up past the storage")
    frames, saved_stats, seconds_before = 0, {}, 0.0
    if resume and checkpoint.exists():
        frames, saved_stats, seconds_before = _resume(checkpoint, env, actor, critic, optimizer)
        env.set_seed(seed + frames)  # a resumed run draws new goals and starts, not the first ones again
        if leader:
            drop_rows_after(run_dir / "ppo", frames)
    elif ranks > 1:
        env.set_seed(seed)  # the ranks' envs were made alike: each draws its own episodes
    broadcast_module(actor), broadcast_module(critic)
    torch.manual_seed(seed + frames)
    gae = make_gae(critic, config.gamma, config.lmbda)
    buffer = minibatch_buffer(replace(config, minibatch=config.minibatch // ranks), module_device(actor))
    loggers = (CSVLogger(exp_name="ppo", log_dir=str(run_dir)), *loggers) if leader else ()
    if leader:
        (run_dir / "config.json").write_text(json.dumps(asdict(config), indent=1))
    total = whole_batches(config.total_frames, config.frames_per_batch * ranks)
    remaining = max(total - frames, 0)
    stats: dict = {}
    if remaining == 0:
        return {**saved_stats, "frames": frames, "seconds": 0.0, "run_seconds": seconds_before,
                "already_complete": True}
    progress = progress and leader
    if total != config.total_frames and progress:
        tqdm.write(f"{config.total_frames:,} frames rounded up to {total:,}: whole batches of {config.frames_per_batch:,}",
                   file=sys.stderr)

    def log(values: dict[str, float]) -> None:
        for logger in loggers:
            for name, value in values.items():
                logger.log_scalar(name, value, step=frames)

    evaluated_at = -1

    def run_eval() -> dict[str, float]:
        nonlocal evaluated_at
        results = {f"eval_{k}": v for k, v in evaluate().items()}
        log(results)
        evaluated_at = frames
        return results

    # normalisers fixed while collecting and updating (see the module doc); worker processes get
    # their copy of the policy in the mode it has when the collector is made
    actor.eval(), critic.eval()
    collector = make_collector(env, actor, config.frames_per_batch, remaining // ranks, env_factory, collector_workers)
    if collector_workers > 1:
        collector.set_seed(config.seed + frames)
    hashes = bfm_hashes(actor)
    start = last_save = time.perf_counter()

    def run_seconds() -> float | None:
        return None if seconds_before is None else seconds_before + time.perf_counter() - start

    def save() -> None:
        if not leader:
            return
        atomic_save({"format": CHECKPOINT_FORMAT, "actor": slim_state_dict(actor), "bfm_hashes": hashes,
                     "critic": critic.state_dict(), "env": env_state_dict(env) if collector_workers == 1 else None,
                     "optimizer": optimizer.state_dict(), "frames": frames, "config": asdict(config),
                     "stats": stats, "metadata": metadata or {}, "seconds": run_seconds()}, checkpoint)

    evaluation = {}
    if not leader:
        evaluate = None  # rank 0 evaluates for the run
    if evaluate is not None and frames == 0:
        if progress:
            tqdm.write("evaluating the untrained policy first (the curve's frame-0 point) ...", file=sys.stderr)
        evaluation = run_eval()
        if progress:
            tqdm.write(f"frame-0 evaluation done in {time.perf_counter() - start:.0f} s; training", file=sys.stderr)
    bar = progress_bar(total, frames, progress)
    try:
        with save_at_exit(save):
            for data in collector:
                losses = ppo_update(data, gae, loss, optimizer, buffer, config)
                _refresh_normalizers((actor, critic), gather_batch(data), getattr(loss, "value_norm", None))
                collector.update_policy_weights_()
                before, frames = frames, frames + data.numel() * ranks
                stats = {**_episode_stats(data), "loss_critic": losses["loss_critic"].item(),
                         "kl": losses["kl_approx"].item()}
                log(stats)
                if evaluate is not None and frames // config.eval_every_frames > before // config.eval_every_frames:
                    evaluation = run_eval()
                stats.update(evaluation)
                bar.set_postfix({k: f"{v:.3g}" for k, v in stats.items()
                                 if k in ("episode_length", "reward_per_step", "eval_success_rate")}, refresh=False)
                bar.update(frames - before)  # global frames, as the bar's total
                if time.perf_counter() - last_save > 60 * config.checkpoint_minutes:
                    save()
                    last_save = time.perf_counter()
            if evaluate is not None and evaluated_at != frames:
                stats.update(run_eval())
    finally:
        collector.shutdown()
        bar.close()
    return {**stats, "frames": frames, "seconds": time.perf_counter() - start, "run_seconds": run_seconds()}
