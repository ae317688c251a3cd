"""The task encoder: the one small network Task Tokens trains (SPEC section 3).

An MLP with ReLU and a running mean/std input normaliser (live, unlike the frozen BFM's) maps the
task goal in the heading frame and the egocentric pelvis/head positions to k tokens of the BFM's
width. Hidden sizes are a config: (256, 256) by default (the reference code's), (512, 512, 512) as
in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from tasktokens.modules.normalizer import RunningNorm
from tasktokens.modules.tokenizers import mlp

PAPER_HIDDEN = (512, 512, 512)


class TaskEncoder(nn.Module):
    """(goal (N, g), body_pos (N, 6)) -> task tokens (N, num_tokens, width)."""

    def __init__(self, goal_size: int, width: int, hidden: Sequence[int] = (256, 256), num_tokens: int = 1,
                 body_size: int = 6) -> None:
        super().__init__()
        if num_tokens < 1:
            raise ValueError(f"num_tokens must be >= 1, got {num_tokens}")
        self.width, self.num_tokens = width, num_tokens
        self.norm = RunningNorm(goal_size + body_size)
        self.net = mlp([goal_size + body_size, *hidden, num_tokens * width])

    def forward(self, goal: torch.Tensor, body_pos: torch.Tensor) -> torch.Tensor:
        x = self.norm(torch.cat((goal, body_pos), dim=-1))
        return self.net(x).view(*x.shape[:-1], self.num_tokens, self.width)
