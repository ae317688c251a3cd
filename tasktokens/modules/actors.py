"""Actor graphs: Task Tokens on a frozen BFM, and the critic (SPEC section 3, DESIGN section 1).

    task encoder (trainable) --> ("tokens", "task") --+
    state, ("prior", ...) ----------------------------+--> BFM (frozen) --> loc ; fixed sigma --> scale
    ProbabilisticActor(loc, scale) --> action, action_log_prob

The intermediate task token is dropped from the output (rollouts keep loc, scale, action and its
log-prob only).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from tasktokens import keys
from tasktokens.checkpoints import env_actuation
from tasktokens.envs.priors import prior_spec
from tasktokens.envs.tasks.common import TASK_BODY_POS
from tasktokens.modules.bfm import BFM_INPUTS, BehaviorFoundationModel
from tasktokens.modules.normalized_mlp import NormalizedMLP, NormalizedValue
from tasktokens.modules.task_encoder import TaskEncoder

TASK_TOKENS = keys.TASK_TOKENS
PRIOR_INPUTS = {name: key for name, key in BFM_INPUTS.items() if name != "observation"}


class BFMPolicyHead(nn.Module):
    """Runs the BFM on its named inputs (with extra task tokens, if given); an env that emits no
    priors gets every prior token hidden, built from the prior spec on the observation's device.
    The scale is exp(log_std), the BFM's own fixed sigma when log_std is None."""

    def __init__(self, bfm: BehaviorFoundationModel, log_std: float | None = None) -> None:
        super().__init__()
        self.bfm = bfm
        self.log_std = log_std

    def forward(self, observation: torch.Tensor, targets: torch.Tensor | None = None,
                target_slots: torch.Tensor | None = None, target_mask: torch.Tensor | None = None,
                text: torch.Tensor | None = None, text_mask: torch.Tensor | None = None,
                task_tokens: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if targets is None:  # no prior inputs: all of them hidden
            hidden = prior_spec(observation.shape[:-1], device=observation.device).zero()
            targets, target_slots, target_mask, text, text_mask = (hidden[key] for key in PRIOR_INPUTS.values())
        loc = self.bfm(observation, targets, target_slots, target_mask, text, text_mask, extra_tokens=task_tokens)
        log_std = self.bfm.log_std if self.log_std is None else torch.full_like(self.bfm.log_std, self.log_std)
        return loc, log_std.exp().expand_as(loc)


def bfm_head_in_keys(with_priors: bool, with_task_tokens: bool) -> dict:
    """BFMPolicyHead's in_keys: its keyword arguments mapped to the TensorDict keys they read."""
    return {"observation": keys.OBSERVATION, **(PRIOR_INPUTS if with_priors else {}),
            **({"task_tokens": TASK_TOKENS} if with_task_tokens else {})}


def _has_priors(env) -> bool:
    return keys.PRIOR in env.observation_spec.keys()


def _check_bfm_env(env, bfm: BehaviorFoundationModel) -> None:
    """Refuse an env the BFM cannot act in as it was pretrained: another actuation (other gains: the
    same action asks other torques) or transforms that rewrite its inputs."""
    have = env_actuation(env)
    if have is not None and have != bfm.actuation:
        raise ValueError(f"the BFM was distilled on the {bfm.actuation!r} actuation; this env has {have!r} "
                         f"(build it with make_env(..., actuation={bfm.actuation!r}))")
    _refuse_rewritten_bfm_inputs(env)


def _refuse_rewritten_bfm_inputs(env) -> None:
    """Refuse an env whose transforms rewrite what the frozen BFM reads (the state observation or
    the prior tokens): the BFM normalises its inputs with the statistics of its pretraining, and an
    observation normaliser in front of it (torchrl's VecNorm, which ppo_mujoco.py adds) feeds it
    inputs it has never seen, and it falls."""
    from torchrl.envs import TransformedEnv

    read = {keys.OBSERVATION, *BFM_INPUTS.values()}
    while isinstance(env, TransformedEnv):
        for transform in env.transform:
            written = {k if isinstance(k, str) else tuple(k) for k in (*transform.in_keys, *transform.out_keys)}
            rewritten = sorted(str(k) for k in written & read)
            if rewritten:
                raise ValueError(f"{type(transform).__name__} rewrites {', '.join(rewritten)}, which the frozen BFM "
                                 "reads as it was pretrained (it normalises its own inputs); leave it out of the env "
                                 "of a BFM actor")
        env = env.base_env


def make_task_token_actor(env, bfm: BehaviorFoundationModel, hidden: Sequence[int] = (256, 256),
                          num_tokens: int = 1, log_std: float | None = None) -> ProbabilisticActor:
    """Task Tokens: a trainable TaskEncoder feeding a frozen BFM; a Normal with the BFM's fixed sigma,
    or exp(log_std) (a BFM distilled from noise-free rollouts can fall under its own sigma)."""
    if not bfm.frozen:
        raise ValueError("make_task_token_actor needs a frozen BFM (load_bfm() or bfm.freeze()); "
                         "use make_finetune_actor to train the BFM too")
    return _actor(env, bfm, hidden, num_tokens, log_std)


def make_finetune_actor(env, bfm: BehaviorFoundationModel, hidden: Sequence[int] = (256, 256),
                        num_tokens: int = 1, log_std: float | None = None) -> ProbabilisticActor:
    """The full fine-tuning baseline: the same graph with every BFM parameter trainable."""
    if bfm.frozen:
        raise ValueError("make_finetune_actor needs an unfrozen BFM (load_bfm(frozen=False))")
    return _actor(env, bfm, hidden, num_tokens, log_std)


def make_jc_actor(env, bfm: BehaviorFoundationModel) -> ProbabilisticActor:
    """The J.C.-only baseline: no task token, the frozen BFM driven by the env's hand-made priors."""
    if not _has_priors(env):
        raise ValueError('the J.C.-only baseline needs an env with priors (make_env(..., priors="jc"))')
    _check_bfm_env(env, bfm)
    head = TensorDictModule(BFMPolicyHead(bfm.freeze() if not bfm.frozen else bfm),
                            in_keys=bfm_head_in_keys(True, False), out_keys=[keys.LOC, keys.SCALE])
    return _normal_actor(env, head)


class GaussianMLP(nn.Module):
    """PPO-from-scratch actor: MLP on (state, goal, pelvis/head) -> mean, fixed sigma."""

    def __init__(self, in_size: int, action_size: int, hidden: Sequence[int], log_std: float) -> None:
        super().__init__()
        self.net = NormalizedMLP(in_size, hidden, action_size)
        self.register_buffer("log_std", torch.full((action_size,), log_std))

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.net(*inputs)
        return loc, self.log_std.exp().expand_as(loc)


def make_mlp_actor(env, hidden: Sequence[int] = (1024, 512), log_std: float = -2.9) -> ProbabilisticActor:
    """The PPO-from-scratch baseline: an MLP actor with the BFM's fixed sigma."""
    in_keys = [keys.OBSERVATION, keys.TASK_GOAL, TASK_BODY_POS]
    size = sum(env.observation_spec[k].shape[-1] for k in in_keys)
    module = TensorDictModule(GaussianMLP(size, env.action_spec.shape[-1], hidden, log_std), in_keys=in_keys,
                              out_keys=[keys.LOC, keys.SCALE])
    return _normal_actor(env, module)


def _normal_actor(env, module) -> ProbabilisticActor:
    return ProbabilisticActor(module, in_keys=[keys.LOC, keys.SCALE], distribution_class=IndependentNormal,
                              spec=env.full_action_spec_unbatched, return_log_prob=True)


def _actor(env, bfm, hidden, num_tokens, log_std) -> ProbabilisticActor:
    _check_bfm_env(env, bfm)
    goal_size = env.observation_spec[keys.TASK_GOAL].shape[-1]
    encoder = TensorDictModule(TaskEncoder(goal_size, bfm.config.width, hidden, num_tokens),
                               in_keys=[keys.TASK_GOAL, TASK_BODY_POS], out_keys=[TASK_TOKENS])
    head = TensorDictModule(BFMPolicyHead(bfm, log_std=log_std), in_keys=bfm_head_in_keys(_has_priors(env), True),
                            out_keys=[keys.LOC, keys.SCALE])
    return _normal_actor(env, TensorDictSequential(encoder, head, selected_out_keys=[keys.LOC, keys.SCALE]))


def make_critic(env, hidden: Sequence[int] = (1024, 1024, 1024)) -> ValueOperator:
    """A fresh MLP critic on (state, task goal, pelvis/head), writing state_value, with value
    normalisation (NormalizedValue)."""
    spec = env.observation_spec
    in_keys = [keys.OBSERVATION, keys.TASK_GOAL, TASK_BODY_POS]
    size = sum(spec[k].shape[-1] for k in in_keys)
    return ValueOperator(NormalizedValue(NormalizedMLP(size, hidden)), in_keys=in_keys)
