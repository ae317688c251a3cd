"""Value networks: an MLP with a running input normaliser on the concatenated inputs."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from tasktokens.modules.normalizer import RunningNorm
from tasktokens.modules.tokenizers import mlp


class CriticNet(nn.Module):
    """(*inputs (N, ...)) -> value (N, 1)."""

    def __init__(self, in_size: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.net = mlp([in_size, *hidden, 1])

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(torch.cat(inputs, dim=-1)))
