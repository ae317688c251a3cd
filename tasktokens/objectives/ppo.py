"""The PPO objective of Task Tokens (SPEC section 3): ClipPPOLoss plus the bounds loss.

Clip 0.2, no entropy bonus, clipped value loss, normalised advantages, value normalisation (with a
NormalizedValue critic, the value loss and its clip live in normalised units); and, as in the reference
code, a bounds loss 10 * sum(relu(|mu| - 1)^2) that keeps the BFM's action mean inside the action
range. GAE uses gamma 0.99 and lambda 0.95 and bootstraps on truncation (torchrl's GAE reads
`terminated` for that, which the envs emit apart from `truncated`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from tasktokens.modules.normalized_mlp import NormalizedValue

BOUNDS_COEFF = 10.0


def value_norm_of(critic) -> NormalizedValue | None:
    """The value normaliser of a critic from `make_critic` (its module), or None for another one."""
    module = getattr(critic, "module", None)
    return module if isinstance(module, NormalizedValue) else None


class TaskTokensPPOLoss(ClipPPOLoss):
    """ClipPPOLoss that also returns "loss_bounds" on the recomputed action mean, and with a value
    normaliser (`value_norm`, given explicitly) computes the value loss in its normalised units."""

    def __init__(self, actor, critic, bounds_coeff: float = BOUNDS_COEFF, value_norm: NormalizedValue | None = None,
                 **kwargs) -> None:
        super().__init__(actor, critic, **kwargs)
        self.bounds_coeff = bounds_coeff
        self._dist = None
        self.value_norm = value_norm

    def _critic_loss_inputs(self, target_return, state_value, old_state_value):
        """In normalised units when the critic normalises its value (torchrl's PopArt-style hook)."""
        if self.value_norm is None:
            return target_return, state_value, old_state_value
        norm = self.value_norm.normalize
        return norm(target_return), norm(state_value), None if old_state_value is None else norm(old_state_value)

    def _log_weight(self, tensordict: TensorDictBase, adv_shape: torch.Size):
        out = super()._log_weight(tensordict, adv_shape)
        self._dist = out[1]  # the distribution of this forward: its mean is the actor's mu
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        mu = self._dist.mean
        out.set("loss_bounds", self.bounds_coeff * torch.relu(mu.abs() - 1.0).pow(2).sum(-1).mean())
        self._dist = None
        return out


def make_ppo_loss(actor, critic, bounds_coeff: float = BOUNDS_COEFF, value_norm: NormalizedValue | None = None,
                  **overrides) -> TaskTokensPPOLoss:
    """The loss with SPEC's settings; keyword overrides go to ClipPPOLoss (PPOConfig.loss_settings
    gives a run's). `value_norm` defaults to the normaliser of a `make_critic` critic."""
    settings = dict(clip_epsilon=0.2, entropy_coeff=0.0, clip_value=0.2, loss_critic_type="l2",
                    normalize_advantage=True, critic_coeff=1.0)
    return TaskTokensPPOLoss(actor, critic, bounds_coeff=bounds_coeff,
                             value_norm=value_norm if value_norm is not None else value_norm_of(critic),
                             **{**settings, **overrides})


def make_gae(critic, gamma: float = 0.99, lmbda: float = 0.95) -> GAE:
    return GAE(gamma=gamma, lmbda=lmbda, value_network=critic, average_gae=False)
