"""How far a BFM follows its prompt: speed, stop and turn asks, noise, prompt authority, latent.

Every measurement is of the frozen BFM alone on Direction's hand-made J.C. prior (nothing
trained), the figures a Task Token can only build on:

- `asked_rollout`: envs started from standing (or from walk frames) and asked one speed and one
  change of direction; per step the speed along the target, the planar speed, the heading error
  and falls;
- `prompt_authority`: at the same walking states, the RMS action difference that two asks make
  (turn left 90 deg vs right 90 deg, ahead vs stop, ...); PPO's exploration sigma is the scale;
- `latent_kl` and `latent_gain`: KL(posterior || prior) on masked tracking data, and how far the
  action moves when z is drawn at the prior's own sigma instead of its mean;
- `survival`: walkers that stay up under Gaussian action noise;
- `token_reach`: for a trained task token, how far it moves the action against no token, against a
  random token of its norm, and how far a token of its norm can move it (gradient ascent on the
  token): whether the BFM leaves a token room, and how much of it training used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from tasktokens import keys
from tasktokens.envs import make_env, priors
from tasktokens.envs.motion import MotionLibrary, default_motion_dir
from tasktokens.envs.observations import heading
from tasktokens.envs.tasks.common import wrap_angle
from tasktokens.envs.tasks.direction import SEGMENT_STEPS
from tasktokens.modules.bfm import BehaviorFoundationModel, bfm_inputs
from tasktokens.training.masking import TargetMasker

STARTS = ("stand", "walk")
STAND_CLIP = "stand_then_still"  # motion set v2's idle clip
WALK_CLIPS = ("walk", "walk_forward")


def motion_v2_dir() -> Path:
    return default_motion_dir().with_name("motions_v2")


def start_library(starts: str) -> MotionLibrary | None:
    """The clips episodes start from: v2's stand, the core set's straight walks, or ("task")
    Direction's own starts (its walk and turn frames; None: the env's default library)."""
    if starts not in (*STARTS, "task"):
        raise ValueError(f"starts must be one of {(*STARTS, 'task')}, got {starts!r}")
    if starts == "task":
        return None
    if starts == "stand":
        return MotionLibrary([STAND_CLIP], mirror=False, path=motion_v2_dir())
    return MotionLibrary(list(WALK_CLIPS))


def mean_action(bfm: BehaviorFoundationModel, td, log_std: float | None = None,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """The BFM's action mean on the env's prior, plus Gaussian noise of `log_std`, in the action box."""
    with torch.no_grad():
        action = bfm(**bfm_inputs(td))
    if log_std is not None:
        action = action + float(np.exp(log_std)) * torch.randn(action.shape, generator=generator)
    return action.clamp(-1.0, 1.0)


def _ask(env, speed: float, turn: np.ndarray) -> None:
    """Set every env's Direction goal: `turn` rad from its current heading, at `speed`."""
    base = env.base_env
    angle = heading(base.sim.body_arrays().rot) + turn
    base.task.angle[:], base.task.speed[:] = angle, speed
    base.task.direction[:] = np.stack((np.cos(angle), np.sin(angle)), -1)


@dataclass
class Rollout:
    """Per step (steps, N): speed along the target, planar speed, |heading - target| (rad); and
    (N,) whether the env ever fell."""

    along: np.ndarray
    planar: np.ndarray
    heading_error: np.ndarray
    fell: np.ndarray


def asked_rollout(bfm: BehaviorFoundationModel, speed: float, turn: np.ndarray | float = 0.0, *,
                  num_envs: int = 64, steps: int = 198, starts: str = "stand", seed: int = 0,
                  log_std: float | None = None) -> Rollout:
    """J.C.-only on Direction's evaluation env (no fall termination) from `starts`, asked `speed`
    along `turn` rad (per env, or one for all) from each env's starting heading."""
    if not 1 <= steps < SEGMENT_STEPS:
        raise ValueError(f"steps must be within [1, {SEGMENT_STEPS}): Direction draws a new goal at {SEGMENT_STEPS}")
    env = make_env("direction", num_envs, seed=seed, eval=True, priors="jc", motion=start_library(starts),
                   max_episode_steps=steps + 1, actuation=bfm.actuation)
    base, td = env.base_env, env.reset()
    _ask(env, speed, np.broadcast_to(np.asarray(turn, dtype=np.float64), (num_envs,)))
    td.update(env.base_env.priors(base._context(None)))  # the first step's prior is of the drawn goal
    generator = torch.Generator().manual_seed(seed)
    along, planar, error, fell = [], [], [], np.zeros(num_envs, dtype=bool)
    for _ in range(steps):
        before = base.sim.body_arrays().pos[:, 0, :2].copy()
        td["action"] = mean_action(bfm, td, log_std, generator)
        out, td = env.step_and_maybe_reset(td)
        velocity = (base.sim.body_arrays().pos[:, 0, :2] - before) / base.control_dt
        along.append((velocity * base.task.direction).sum(-1))
        planar.append(np.linalg.norm(velocity, axis=-1))
        error.append(np.abs(wrap_angle(heading(base.sim.body_arrays().rot) - base.task.angle)))
        fell |= out["next", keys.FALLEN].squeeze(-1).numpy()
    return Rollout(np.array(along), np.array(planar), np.array(error), fell)


def survival(bfm: BehaviorFoundationModel, num_envs: int, steps: int, log_std: float | None,
             turn_rate: float = priors.TURN_RATE, seed: int = 0) -> tuple[int, float]:
    """J.C.-only on Direction's training env (random goals, starts from any core clip, fall
    termination): (envs never terminated, mean steps before the first termination)."""
    default_rate, priors.TURN_RATE = priors.TURN_RATE, turn_rate
    try:
        generator = torch.Generator().manual_seed(seed)
        env = make_env("direction", num_envs, seed=seed, priors="jc", max_episode_steps=steps + 1,
                       actuation=bfm.actuation)
        td = env.reset()
        alive, life = np.ones(num_envs, dtype=bool), np.zeros(num_envs)
        for _ in range(steps):
            td["action"] = mean_action(bfm, td, log_std, generator)
            out, td = env.step_and_maybe_reset(td)
            alive &= ~out["next", keys.DONE].squeeze(-1).numpy()
            life += alive
        return int(alive.sum()), float(life.mean())
    finally:
        priors.TURN_RATE = default_rate


def walking_states(bfm: BehaviorFoundationModel, num_envs: int, steps: int = 30, seed: int = 0):
    """(env, td) after `steps` of J.C.-only walking straight ahead at 1 m/s from walk frames."""
    env = make_env("direction", num_envs, seed=seed, eval=True, priors="jc", motion=start_library("walk"),
                   max_episode_steps=steps + 2, actuation=bfm.actuation)
    td = env.reset()
    for _ in range(steps):
        _ask(env, 1.0, np.zeros(num_envs))
        td.update(env.base_env.priors(env.base_env._context(None)))
        td["action"] = mean_action(bfm, td)
        _, td = env.step_and_maybe_reset(td)
    return env, td


def _rms(delta: torch.Tensor) -> float:
    """RMS over every env and joint: the scale all the action-change figures here are quoted in."""
    return delta.pow(2).mean().sqrt().item()


def prompt_authority(bfm: BehaviorFoundationModel, env, td, ask_a: tuple[float, float],
                     ask_b: tuple[float, float]) -> float:
    """RMS (over envs and joints) of the action difference between two (speed, turn) asks at the
    same states."""
    actions = []
    for speed, turn in (ask_a, ask_b):
        _ask(env, speed, np.full(env.batch_size[0], turn))
        actions.append(mean_action(bfm, td.clone().update(env.base_env.priors(env.base_env._context(None)))))
    return _rms(actions[0] - actions[1])


def latent_gain(bfm: BehaviorFoundationModel, td, seed: int = 0) -> float:
    """RMS action change when z is drawn at the prior's sigma instead of z = mu_prior."""
    generator = torch.Generator().manual_seed(seed)
    inputs = bfm_inputs(td)
    with torch.no_grad():
        mu, logvar = bfm.prior(*bfm.tokens(**inputs))
        z = mu + (0.5 * logvar).exp() * torch.randn(mu.shape, generator=generator)
        change = bfm.decode(inputs["observation"], z) - bfm.decode(inputs["observation"], mu)
    return _rms(change)


def latent_kl(bfm: BehaviorFoundationModel, motion: MotionLibrary, num_envs: int = 64, steps: int = 30,
              seed: int = 0) -> float:
    """Mean KL(posterior || prior) (nats) on tracking states under the distillation's masking,
    the expert replaced by the BFM's own mean action."""
    from tasktokens.objectives.distillation import kl_residual
    from tasktokens.training.distill import unmasked_future

    env = make_env("tracking", num_envs, seed=seed, priors="jc+text", motion=motion, actuation=bfm.actuation)
    generator = torch.Generator().manual_seed(seed)
    masker = TargetMasker(num_envs, generator)
    td, start, kls = env.reset(), torch.ones(num_envs, dtype=torch.bool), []
    for _ in range(steps):
        inputs = bfm_inputs(masker(td.clone(), start))
        with torch.no_grad():
            mu_p, logvar_p = bfm.prior(*bfm.tokens(**inputs))
            mu_e, logvar_e = bfm.posterior_residual(inputs["observation"], unmasked_future(td))
            kls.append(kl_residual(mu_p, logvar_p, mu_e, logvar_e).mean().item())
            td["action"] = bfm.decode(inputs["observation"], mu_p).clamp(-1.0, 1.0)
        out, td = env.step_and_maybe_reset(td)
        start = out["next", keys.DONE].reshape(num_envs)
    return float(np.mean(kls))


def visited_states(checkpoint: str | Path | None, jc_task: str | None, bfm_path: str | Path | None, envs: int,
                   steps: int):
    """(actor, its BFM, every state of its evaluation rollout flattened to one batch): a `tasktokens
    train` checkpoint's policy, or with jc_task instead the J.C.-only baseline, `envs` envs for
    `steps` steps at the mean action: the states the token figures are measured at."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from tasktokens.training.task_tokens import load_eval_policy

    policy = load_eval_policy(checkpoint, jc_task, bfm_path)
    actor = policy.actor
    model = next(m for m in actor.modules() if isinstance(m, BehaviorFoundationModel))
    env = policy.eval_env(envs)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        visited = env.rollout(steps, actor, break_when_any_done=False).reshape(-1)
    env.close()
    return actor, model, visited


def spread_index(count: int, most: int) -> torch.Tensor:
    """At most `most` indices into `count` rows, evenly spaced from the first to the last: a
    subsample of a rollout's visited states that covers all of its steps."""
    return torch.linspace(0, count - 1, min(most, count)).long()


def token_reach(bfm: BehaviorFoundationModel, inputs: dict[str, torch.Tensor], tokens: torch.Tensor,
                norm_scales: tuple[float, ...] = (1.0, 3.0), steps: int = 60, seed: int = 0) -> dict[str, float]:
    """At the states `inputs` (the BFM's forward arguments, N rows) with the trained task tokens
    `tokens` (N, k, d): the RMS action change of the trained token against no token, of a random
    token of the same norm per row, and, per scale c of `norm_scales`, of a token found by `steps`
    of Adam ascent on that change with its norm held at most c times the trained token's."""
    if tokens.ndim != 3 or tokens.shape[0] != inputs["observation"].shape[0]:
        raise ValueError(f"tokens must be (N, k, d) with N = the states' {inputs['observation'].shape[0]}, "
                         f"got {tuple(tokens.shape)}")
    norm = tokens.norm(dim=-1, keepdim=True)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        none = bfm(**inputs)
        random = torch.randn(tokens.shape, generator=generator)
        out = {"trained": _rms(bfm(**inputs, extra_tokens=tokens) - none),
               "random": _rms(bfm(**inputs, extra_tokens=random / random.norm(dim=-1, keepdim=True) * norm) - none),
               "token_norm": norm.mean().item(),
               "state_token_norm": bfm.state_tokens(inputs["observation"]).norm(dim=-1).mean().item()}
    for scale in norm_scales:
        free = tokens.detach().clone().requires_grad_(True)
        optimizer = torch.optim.Adam([free], lr=0.05)
        for _ in range(steps):
            loss = -(bfm(**inputs, extra_tokens=free) - none).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            with torch.no_grad():  # back onto the ball of c times the trained token's norm
                free.mul_(torch.clamp(scale * norm / free.norm(dim=-1, keepdim=True), max=1.0))
        with torch.no_grad():
            out[f"reach_x{scale:g}"] = _rms(bfm(**inputs, extra_tokens=free) - none)
    return out


def token_noise(bfm: BehaviorFoundationModel, inputs: dict[str, torch.Tensor], sigma: float, num_tokens: int = 1,
                seed: int = 0) -> tuple[float, torch.Tensor]:
    """What exploring in token space would explore with at the states `inputs`: two independent
    draws of task tokens with per-dimension sigma `sigma`; the RMS action difference between them
    over sqrt(2), a per-draw spread on the scale of PPO's per-joint action sigma. Returns the
    spread and the first draw (`token_reach` on it gives the draw against no token)."""
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    generator = torch.Generator().manual_seed(seed)
    shape = (inputs["observation"].shape[0], num_tokens, bfm.config.width)
    a, b = (sigma * torch.randn(shape, generator=generator) for _ in range(2))
    with torch.no_grad():
        return _rms(bfm(**inputs, extra_tokens=a) - bfm(**inputs, extra_tokens=b)) / math.sqrt(2), a
