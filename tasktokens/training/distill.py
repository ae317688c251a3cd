"""Stage 2 of BFM pretraining: online distillation (DAgger) of the tracking expert into the BFM.

Each iteration the student drives the tracking envs with its own action from randomly masked
prior tokens, the frozen expert labels every visited state with its action mean, and the student is
trained on the batch by MSE to the labels plus the ramped KL (objectives/distillation.py).
During a short warm-up (`expert_warmup_frames`) each env executes the expert's action instead with a
probability falling linearly from 1 to 0 (DAgger's beta mixture): an untrained student falls within
a few steps, so without it the first batches hold little but falls, which costs CPU hours.
`lr_decay_frames` anneals the learning rate linearly to 0 over the run's last frames: at a constant
rate, DAgger's checkpoints swing by a few clips from one to the next, and the annealed end settles
them. `rollout_log_std` adds Gaussian noise of that log-std to the executed action: rolled out by
its mean alone, the student never visits (and the expert never labels) the states that the
exploration noise of PPO through the frozen BFM leads to, and it falls there
(benchmarks/jc_survival.py). The noise can ramp in from 0 (DART-style: `noise_ramp_start`,
`noise_ramp_frames`), so that the states it reaches stay ones the student can be taught.
`rollout_latent="posterior"` acts, as the reference's DAgger does, on the posterior latent with
a noise drawn once per episode (z = mu_p + mu_e + sigma_e * eps); "prior" acts on z = mu_p.
`kl_free_nats` is a floor below which a sample's KL is not penalised (free bits): with the ramped
coefficient alone the KL of the shipped BFM fell to 6e-4 nats and the decoder stopped reading z.
`prior_weight` also trains the action decoded from z = mu_prior (objectives/distillation.py).
`walk_prompts` is the share of locomotion episodes the tracking task conditions by a walking prompt
fitted to the clip, the shape of the tasks' hand-made J.C. prompts (envs/tasks/tracking.py): set on
the env's task at the start of the run. `ask_prompts` is the share prompted instead with a drawn
Direction goal, their reference matched to it (motion matching, the same module).
Normalisers move between iterations only, as in training/ppo.py.
Resumable: the student (a BFM checkpoint), the optimiser state and the env's (the tracking
curriculum) are written atomically every few minutes and at the end.
"""

from __future__ import annotations

import json
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.record.loggers.csv import CSVLogger

from tasktokens import keys
from tasktokens.training import require_at_least
from tasktokens.training.distributed import (RANK_SEED_STRIDE, average_gradients, broadcast_module, gather_batch,
                                             is_leader, world)
from tasktokens.training.loggers import drop_rows_after
from tasktokens.checkpoints import (atomic_save, env_actuation, env_state_dict, load_checkpoint, load_env_state_dict,
                                    run_dir_lock, save_at_exit)
from tasktokens.envs.priors import TARGET_SLOTS, TARGETS
from tasktokens.envs.tasks.tracking import DRIFT
from tasktokens.modules.bfm import BFM_INPUTS, BehaviorFoundationModel, bfm_inputs, load_bfm, save_bfm
from tasktokens.names import DEFAULT_ACTUATION
from tasktokens.objectives.distillation import DistillationLoss, kl_coefficient
from tasktokens.training.masking import TargetMasker
from tasktokens.training.ppo import progress_bar

ROLLOUT_LATENTS = ("posterior", "prior")

@dataclass
class DistillConfig:
    total_frames: int = 5_000_000
    steps_per_iteration: int = 32
    epochs: int = 2
    minibatch: int = 512
    lr: float = 2e-4
    kl_ramp_frames: int = 2_000_000
    expert_warmup_frames: int = 300_000
    lr_decay_frames: int = 0
    rollout_log_std: float | None = None
    noise_ramp_start: int = 0
    noise_ramp_frames: int = 0
    rollout_latent: str = "posterior"
    kl_free_nats: float = 0.0
    prior_weight: float = 0.0  # weight of the MSE of the prior latent's action (objectives/distillation.py)
    jc_pattern: float = 0.0  # the share of episodes conditioned as the tasks' J.C. priors do (training/masking.py)
    walk_prompts: float = 0.0  # the share of locomotion episodes prompted as Direction's J.C. prior (tracking.py)
    ask_prompts: float = 0.0  # the share prompted with a drawn Direction goal, the reference matched to it (tracking.py)
    ask_speed_cap: float | None = None  # m/s: the fastest travel the ask matcher looks for (tracking.py)
    leash: float | None = None  # m: the reference is dragged after a rollout that drifts farther (tracking.py)
    drift: float = DRIFT  # m: a body farther than this from its reference ends the episode (tracking.py)
    resync: bool = False  # a drifted episode goes on from the library frame nearest its pose (tracking.py)
    grad_clip: float = 1.0
    checkpoint_minutes: float = 3.0
    seed: int = 0

    def __post_init__(self) -> None:
        require_at_least(self, ("total_frames", "steps_per_iteration", "epochs", "minibatch"))
        require_at_least(self, ("expert_warmup_frames", "lr_decay_frames", "noise_ramp_start", "noise_ramp_frames"), 0)
        if self.rollout_log_std is not None and not math.isfinite(self.rollout_log_std):
            raise ValueError(f"rollout_log_std must be finite or None, got {self.rollout_log_std}")
        if self.rollout_latent not in ROLLOUT_LATENTS:
            raise ValueError(f"rollout_latent must be one of {ROLLOUT_LATENTS}, got {self.rollout_latent!r}")
        if self.rollout_log_std is None and (self.noise_ramp_start or self.noise_ramp_frames):
            raise ValueError("noise_ramp_start / noise_ramp_frames ramp the rollout noise in: give rollout_log_std too")
        if not (math.isfinite(self.kl_free_nats) and self.kl_free_nats >= 0):
            raise ValueError(f"kl_free_nats must be a finite number >= 0, got {self.kl_free_nats}")
        if not (math.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise ValueError(f"prior_weight must be a finite number >= 0, got {self.prior_weight}")
        if not (math.isfinite(self.drift) and self.drift > 0):
            raise ValueError(f"drift must be a finite number > 0 (m), got {self.drift}")
        for name in ("leash", "ask_speed_cap"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0 or None, got {value}")
        for name in ("jc_pattern", "walk_prompts", "ask_prompts"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")

    def expert_share(self, frames: int) -> float:
        """Probability that an env executes the expert's action at this point of training."""
        if self.expert_warmup_frames == 0:
            return 0.0
        return max(0.0, 1.0 - frames / self.expert_warmup_frames)

    def noise_std(self, frames: int) -> float:
        """The rollout noise's std at this point: exp(rollout_log_std), ramped in linearly from 0
        over `noise_ramp_frames` from `noise_ramp_start` (0 before it; no ramp: all at once)."""
        if self.rollout_log_std is None or frames < self.noise_ramp_start:
            return 0.0
        ramp = 1.0 if self.noise_ramp_frames == 0 else min(1.0, (frames - self.noise_ramp_start) / self.noise_ramp_frames)
        return math.exp(self.rollout_log_std) * ramp

    def lr_at(self, frames: int) -> float:
        """`lr`, falling linearly to 0 over the last `lr_decay_frames` of `total_frames`."""
        if self.lr_decay_frames == 0:
            return self.lr
        return self.lr * min(1.0, max(0.0, (self.total_frames - frames) / self.lr_decay_frames))


def rollout_action(student_action: torch.Tensor, label: torch.Tensor, config: DistillConfig, frames: int,
                   generator: torch.Generator) -> torch.Tensor:
    """The action an env executes: the student's mean, or the expert's label with the warm-up's
    share, plus the rollout noise; clamped to the action box."""
    action = student_action
    share = config.expert_share(frames)
    if share > 0:
        steered = torch.rand(len(action), 1, generator=generator) < share
        action = torch.where(steered, label, action)
    std = config.noise_std(frames)
    if std > 0:
        action = action + std * torch.randn(action.shape, generator=generator)
    return action.clamp(-1.0, 1.0)


def student_mean(student: BehaviorFoundationModel, inputs: dict[str, torch.Tensor], future: torch.Tensor,
                 eps: torch.Tensor, latent: str) -> torch.Tensor:
    """The student's action mean in a rollout: on z = mu_p ("prior"), or on the posterior latent
    z = mu_p + mu_e + sigma_e * eps with the episode's noise eps ("posterior")."""
    if latent == "prior":
        return student(**inputs)
    mu_p, _ = student.prior(*student.tokens(**inputs))
    mu_e, logvar_e = student.posterior_residual(inputs["observation"], future)
    return student.decode(inputs["observation"], mu_p + mu_e + eps * (0.5 * logvar_e).exp())


def unmasked_future(td: TensorDictBase) -> torch.Tensor:
    """The unmasked sparse future, flat: what the posterior sees."""
    targets = torch.cat((td.get(TARGETS), td.get(TARGET_SLOTS).to(td.get(TARGETS).dtype)), -1)
    return targets.flatten(1)


@torch.no_grad()
def _refresh_normalizers(student: BehaviorFoundationModel, batch: TensorDictBase) -> None:
    student.train()
    inputs = {k: v for k, v in batch.items() if k in BFM_INPUTS}
    student.tokens(**inputs)
    student.posterior_residual(inputs["observation"], batch[keys.FUTURE])
    student.decoder_norm(inputs["observation"])
    student.eval()


def distill(env, expert, student: BehaviorFoundationModel, config: DistillConfig, run_dir: str | Path,
            resume: bool = True, progress: bool = True) -> dict:
    """Train `student` to imitate `expert` on `env` (a tracking env with priors="jc+text"); the run
    directory is held for the whole run (a second trainer on it is refused). Under torchrun each
    rank rolls out its own envs, the minibatch is shared out over the ranks, the gradients are
    averaged and the normalisers read every rank's batch (training/distributed.py); rank 0 logs
    and saves, frame counts are global."""
    with run_dir_lock(run_dir) if is_leader() else nullcontext():
        return _distill(env, expert, student, config, Path(run_dir), resume, progress)


def _distill(env, expert, student: BehaviorFoundationModel, config: DistillConfig, run_dir: Path, resume: bool,
             progress: bool) -> dict:
    state_path, student_path = run_dir / "distill_state.pt", run_dir / "student.pt"
    rank, ranks = world()
    if config.minibatch % ranks:
        raise ValueError(f"minibatch ({config.minibatch}) must be a multiple of the ranks ({ranks})")
    leader, seed = rank == 0, config.seed + rank * RANK_SEED_STRIDE
    optimizer = torch.optim.Adam(student.parameters(), lr=config.lr)
    frames = 0
    actuation = env_actuation(env) or DEFAULT_ACTUATION
    student.actuation = actuation  # what save_bfm records
    if resume and state_path.exists():
        saved = load_bfm(student_path, frozen=False)
        if saved.config != student.config:
            raise ValueError(f"{student_path} is a BFM of another size ({saved.config} there, {student.config} "
                             f"here); restart (--restart) or use another run directory")
        if saved.actuation != actuation:
            raise ValueError(f"{student_path} was distilled on the {saved.actuation!r} actuation, this env has "
                             f"{actuation!r}; restart (--restart) or use another run directory")
        student.load_state_dict(saved.state_dict())
        record = load_checkpoint(state_path)
        optimizer.load_state_dict(record["optimizer"])
        if "env" in record:  # the tracking curriculum; states from before it load without
            load_env_state_dict(env, record["env"], state_path)
        frames = record["frames"]
        env.set_seed(seed + frames)  # a resumed run draws new starts, not the first ones again
        if leader:
            drop_rows_after(run_dir / "distill", frames)
    elif ranks > 1:
        env.set_seed(seed)  # the ranks' envs were made alike: each draws its own episodes
    broadcast_module(student)
    generator = torch.Generator().manual_seed(seed + frames)
    n = env.batch_size.numel()
    masker = TargetMasker(n, generator, jc_pattern=config.jc_pattern)
    task = env.base_env.task
    task.walk_prompts, task.ask_prompts = config.walk_prompts, config.ask_prompts  # drawn from the next reset on
    task.ask_speed_cap = config.ask_speed_cap
    task.check_prompt_settings()
    task.leash, task.drift, task.resync = config.leash, config.drift, config.resync
    loss_fn = DistillationLoss(student)
    expert.eval()
    student.eval()
    logger = CSVLogger(exp_name="distill", log_dir=str(run_dir)) if leader else None
    if leader:
        (run_dir / "distill_config.json").write_text(json.dumps(asdict(config), indent=1))
    stats: dict = {}
    start = last_save = time.perf_counter()
    bar = progress_bar(config.total_frames, frames, progress and leader)
    local_minibatch = config.minibatch // ranks

    def save() -> None:
        if not leader:
            return
        save_bfm(student, student_path, metrics={"frames": frames, **stats})
        atomic_save({"optimizer": optimizer.state_dict(), "env": env_state_dict(env), "frames": frames,
                     "config": asdict(config)}, state_path)

    td = env.reset()
    episode_start = torch.ones(n, dtype=torch.bool)
    eps = torch.zeros(n, student.config.latent)
    try:
        with save_at_exit(save):
            while frames < config.total_frames:
                records = []
                share, noise_std = config.expert_share(frames), config.noise_std(frames)
                resyncs, switches = task.resyncs.sum(), task.switches.sum()
                for group in optimizer.param_groups:
                    group["lr"] = config.lr_at(frames)
                for _ in range(config.steps_per_iteration):
                    inputs = bfm_inputs(masker(td.clone(), episode_start))
                    future = unmasked_future(td)
                    fresh = int(episode_start.sum())
                    eps[episode_start] = torch.randn(fresh, eps.shape[1], generator=generator)
                    with torch.no_grad():
                        label = expert(td.clone()).get(keys.LOC)
                        mean = student_mean(student, inputs, future, eps, config.rollout_latent)
                        action = rollout_action(mean, label, config, frames, generator)
                    records.append(TensorDict({**inputs, keys.FUTURE: future, keys.LABEL: label}, batch_size=[n]))
                    out, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
                    episode_start = out["next", keys.DONE].reshape(n)
                batch = torch.cat(records)
                beta = kl_coefficient(frames, config.kl_ramp_frames)
                for _ in range(config.epochs):
                    for idx in torch.randperm(len(batch), generator=generator).split(local_minibatch):
                        mb = batch[idx]
                        losses = loss_fn({k: mb.get(k) for k in BFM_INPUTS}, mb.get(keys.FUTURE), mb.get(keys.LABEL), beta,
                                         config.kl_free_nats, config.prior_weight)
                        optimizer.zero_grad()
                        losses["loss"].backward()
                        average_gradients(student.parameters())
                        torch.nn.utils.clip_grad_norm_(student.parameters(), config.grad_clip)
                        optimizer.step()
                _refresh_normalizers(student, gather_batch(batch))
                frames += len(batch) * ranks
                stats = {**{k: losses[k].item() for k in losses if k != "loss"}, "beta": beta, "expert_share": share,
                         "lr": optimizer.param_groups[0]["lr"], "noise_std": noise_std,
                         **({"resyncs": float(task.resyncs.sum() - resyncs) / len(batch)} if config.resync else {}),
                         **({"ask_switches": float(task.switches.sum() - switches) / len(batch)}
                            if config.ask_prompts else {})}
                for name, value in stats.items() if leader else ():
                    logger.log_scalar(name, value, step=frames)
                bar.set_postfix({k: f"{v:.3g}" for k, v in stats.items()}, refresh=False)
                bar.update(len(batch) * ranks)  # global frames, as the bar's total
                if time.perf_counter() - last_save > 60 * config.checkpoint_minutes:
                    save()
                    last_save = time.perf_counter()
    finally:
        bar.close()
    return {**stats, "frames": frames, "seconds": time.perf_counter() - start}
