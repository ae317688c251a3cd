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


class NormalizedValue(nn.Module):
    """A critic that predicts the value in normalised units and outputs it in return units.

    SPEC's value normalisation: the statistics are those of the value targets, updated between PPO
    iterations (`update_targets`); the PPO loss (objectives/ppo.py) maps targets, predictions and old
    values back into normalised units, so the critic's MSE and its clip radius do not scale with the
    task's returns.
    """

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net
        self.targets = RunningNorm(1)  # used through its statistics only: never called, never clipped

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.targets.var + self.targets.eps)

    def normalize(self, value: torch.Tensor) -> torch.Tensor:
        return (value - self.targets.mean) / self.std

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.targets.mean + self.std * self.net(*inputs)

    def update_targets(self, value_target: torch.Tensor) -> None:
        self.targets.update(value_target.reshape(-1, 1))
