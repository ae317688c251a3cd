"""An MLP behind a running input normaliser, on concatenated inputs: critics and the MLP baseline."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from tasktokens.modules.normalizer import RunningNorm
from tasktokens.modules.tokenizers import mlp


class NormalizedMLP(nn.Module):
    """(*inputs (N, ...)) -> (N, out_size); out_size 1 makes a value network."""

    def __init__(self, in_size: int, hidden: Sequence[int], out_size: int = 1) -> None:
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.net = mlp([in_size, *hidden, out_size])

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(torch.cat(inputs, dim=-1)))
