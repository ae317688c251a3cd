"""Token encoders and the token sequence the BFM's transformer reads.

Every input gets its own small MLP with a running mean/std normaliser, projecting to the
transformer width (MaskedMimic's MLP_WithNorm). A TokenSequence concatenates any set of token
groups, each (N, k, d) with a visibility mask (N, k), True = visible; extra groups such as a task
token need no change to the BFM.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from tasktokens.modules.normalizer import RunningNorm


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TokenEncoder(nn.Module):
    """(..., in_size) -> (..., width): normalise, then an MLP."""

    def __init__(self, in_size: int, width: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.net = mlp([in_size, *hidden, width])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(x))


def seen_tokens(tokens: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Tokens (N, k, ...) and visibility (N, k) without the tokens that no row sees."""
    seen = visible.any(0)
    if seen.all():
        return tokens, visible
    return tokens[:, seen], visible[:, seen]


class TokenSequence(nn.Module):
    """Concatenates token groups [(tokens (N, k, d), visible (N, k)), ...] into (N, T, d), (N, T).

    Tokens that no row of the batch can see are left out: a hidden token is never attended to, so
    it changes no visible token's output, and the transformer's cost grows with the sequence. With
    fixed priors most of the sequence is hidden everywhere (Direction's J.C.: 2 of 11 targets, no
    text), and the BFM then runs on 4 tokens instead of 14. The first group's first token (the
    state token) must be visible in every row, so that it stays first.
    """

    def forward(self, groups: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = torch.cat([t for t, _ in groups], dim=1)
        visible = torch.cat([m.reshape(m.shape[0], -1).bool() for _, m in groups], dim=1)
        if tokens.shape[:2] != visible.shape:
            raise ValueError(f"token groups {tokens.shape[:2]} and their masks {visible.shape} disagree")
        return seen_tokens(tokens, visible)
