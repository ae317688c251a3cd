"""The BFM's distillation loss: MSE to the expert's action mean plus a ramped KL (SPEC section 2).

The student's latent during training comes from the residual posterior, which sees the unmasked
future: mu = mu_prior + mu_e, logvar = logvar_e, z = mu + exp(logvar / 2) * eps. The KL of that
posterior from the prior, weighted by a coefficient ramped from 1e-4 to 1e-2, pulls the prior (the
only part used at inference) toward it. Below `free_nats` the KL is not penalised (free bits), so
that the posterior keeps carrying information about the future and the decoder keeps reading z.
The floor is per sample: floored on the batch mean, as it first was, the KL had no gradient in 86%
of v3's minibatches, and the rare states where the prior and the posterior part (the first step
out of a stand, KL 1.4-2.4 nats) were never pulled together, so that the posterior tracked every
stand start and the prior lost the mirrored ones. `prior_weight` adds the MSE of the action decoded
from z = mu_prior, the latent that inference acts on.
"""

from __future__ import annotations

import torch
from torch import nn

from tasktokens.modules.bfm import BehaviorFoundationModel


def kl_residual(mu_p: torch.Tensor, logvar_p: torch.Tensor, mu_e: torch.Tensor, logvar_e: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_p + mu_e, e^logvar_e) || N(mu_p, e^logvar_p)) per sample (N,), summed over dims."""
    kl = 0.5 * (logvar_p - logvar_e + (logvar_e.exp() + mu_e**2) / logvar_p.exp() - 1.0)
    return kl.sum(-1)


def kl_coefficient(frames: int, ramp_frames: int, start: float = 1e-4, end: float = 1e-2) -> float:
    """Linear ramp from start to end over ramp_frames, then end."""
    return start + (end - start) * min(frames / max(ramp_frames, 1), 1.0)


class DistillationLoss(nn.Module):
    """loss = MSE(posterior action) + prior_weight * MSE(prior action) + beta * mean(max(KL, free_nats));
    returns the terms too (the KL averaged over the batch)."""

    def __init__(self, student: BehaviorFoundationModel) -> None:
        super().__init__()
        self.student = student

    def forward(self, inputs: dict[str, torch.Tensor], future: torch.Tensor, label: torch.Tensor,
                beta: float, free_nats: float = 0.0, prior_weight: float = 0.0) -> dict[str, torch.Tensor]:
        s = self.student
        observation = inputs["observation"]
        mu_p, logvar_p = s.prior(*s.tokens(**inputs))
        mu_e, logvar_e = s.posterior_residual(observation, future)
        z = mu_p + mu_e + torch.randn_like(mu_e) * (0.5 * logvar_e).exp()
        mse = (s.decode(observation, z) - label).pow(2).mean()
        kl = kl_residual(mu_p, logvar_p, mu_e, logvar_e)
        loss = mse + beta * kl.clamp_min(free_nats).mean()
        terms = {"mse": mse.detach(), "kl": kl.mean().detach()}
        if prior_weight > 0:
            prior_mse = (s.decode(observation, mu_p) - label).pow(2).mean()
            loss = loss + prior_weight * prior_mse
            terms["prior_mse"] = prior_mse.detach()
        return {"loss": loss, **terms}
