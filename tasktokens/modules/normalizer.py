"""Running mean/std input normalisation, as MaskedMimic puts in front of every token MLP."""

from __future__ import annotations

import torch
from torch import nn


class RunningNorm(nn.Module):
    """Normalises the last dimension by running statistics, updated in training mode.

    The statistics are buffers, so they travel with the state_dict. `frozen` stops the updates
    for good, whatever the module's mode: a frozen BFM keeps its pretraining statistics (SPEC
    fix: the reference code let the frozen normalisers drift during Task Tokens training).
    """

    def __init__(self, size: int, eps: float = 1e-5, clip: float = 5.0) -> None:
        super().__init__()
        self.eps, self.clip = eps, clip
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("var", torch.ones(size))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.frozen = False

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        flat = x.reshape(-1, x.shape[-1]).to(self.mean.dtype)
        n = flat.shape[0]
        if n == 0:
            return
        batch_mean, batch_var = flat.mean(0), flat.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * (n / total).to(self.mean.dtype)
        m2 = self.var * self.count.to(self.var.dtype) + batch_var * n + delta**2 * (self.count * n / total).to(self.var.dtype)
        self.var.copy_(m2 / total.to(self.var.dtype))
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Inside vmap (torchrl's GAE vmaps the value network) in-place statistics cannot be updated.
        if self.training and not self.frozen and not torch._C._functorch.is_batchedtensor(x):
            self.update(x)
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)
