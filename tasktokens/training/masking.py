"""Random visibility of the prior tokens during distillation (SPEC section 2, MaskedMimic's scheme).

Per env: a random subset of the target entries (bodies and the root entry) is shown, each with its
translation slot, its rotation slot or both (or, with probability `full_visible`, every entry with
both slots, so full-body conditioning is in distribution); that choice is kept from step to step with
probability 0.98 and redrawn otherwise (and at episode starts), so the student sees consistent
conditioning over a motion. Each near-future token is dropped with probability 0.1 (time gaps),
the far target is shown with probability 0.5 (SPEC fix: the reference code never showed it, so
far-target prompts such as Reach's were out of distribution), and the text with probability 0.5.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from tasktokens.envs.priors import ENTRIES, NEAR_STEPS, NUM_TARGETS, TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT, TEXT_MASK


class TargetMasker:
    """Applies the random visibility to the ("prior", ...) entries of a batch of envs, in place."""

    def __init__(self, num_envs: int, generator: torch.Generator | None = None, repeat: float = 0.98,
                 entry_visible: float = 0.5, time_gap: float = 0.1, far_visible: float = 0.5,
                 text_visible: float = 0.5, full_visible: float = 0.2) -> None:
        for name, p in (("repeat", repeat), ("entry_visible", entry_visible), ("time_gap", time_gap),
                        ("far_visible", far_visible), ("text_visible", text_visible),
                        ("full_visible", full_visible)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        self.num_envs, self.generator = num_envs, generator
        self.repeat, self.entry_visible, self.time_gap = repeat, entry_visible, time_gap
        self.far_visible, self.text_visible, self.full_visible = far_visible, text_visible, full_visible
        self.slots = torch.zeros(num_envs, ENTRIES, 2, dtype=torch.bool)
        self.redraw(torch.ones(num_envs, dtype=torch.bool))

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=self.generator)

    def redraw(self, envs: torch.Tensor) -> None:
        """New entry/slot choices for the envs marked in `envs` (N,) bool."""
        n = int(envs.sum())
        shown = self._rand(n, ENTRIES) < self.entry_visible
        kind = torch.randint(0, 3, (n, ENTRIES), generator=self.generator)  # translation, rotation, both
        slots = torch.stack((kind != 1, kind != 0), dim=-1) & shown.unsqueeze(-1)
        slots[self._rand(n) < self.full_visible] = True
        self.slots[envs] = slots

    def __call__(self, td: TensorDictBase, episode_start: torch.Tensor | None = None) -> TensorDictBase:
        """Mask td's prior entries (batch (N,)); episode_start (N,) bool forces a redraw there."""
        redraw = self._rand(self.num_envs) >= self.repeat
        if episode_start is not None:
            redraw |= episode_start.reshape(-1)
        if redraw.any():
            self.redraw(redraw)
        token = torch.ones(self.num_envs, NUM_TARGETS, dtype=torch.bool)
        token[:, :NEAR_STEPS] = self._rand(self.num_envs, NEAR_STEPS) >= self.time_gap
        token[:, NEAR_STEPS] = self._rand(self.num_envs) < self.far_visible
        show_targets(td, self.slots, token)
        text = (self._rand(self.num_envs, 1) < self.text_visible) & td.get(TEXT_MASK)
        td.set(TEXT_MASK, text)
        td.set(TEXT, td.get(TEXT) * text)
        return td


def show_targets(td: TensorDictBase, slots: torch.Tensor, token: torch.Tensor) -> TensorDictBase:
    """Show only the chosen target entries, in place: `slots` (N, ENTRIES, 2) bool picks each
    entry's translation / rotation slot, `token` (N, NUM_TARGETS) bool the target tokens. Hidden
    slots get zero features and a token with no slot left is masked, as in the env's own priors."""
    shown = slots.unsqueeze(1) & token[..., None, None]
    visible = token & shown.flatten(2).any(-1) & td.get(TARGET_MASK)
    shown = shown.flatten(2) & td.get(TARGET_SLOTS) & visible.unsqueeze(-1)
    td.set(TARGET_SLOTS, shown)
    td.set(TARGET_MASK, visible)
    td.set(TARGETS, td.get(TARGETS) * _feature_mask(shown, visible).to(td.get(TARGETS).dtype))
    return td


def _feature_mask(slots: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """(N, T, F) keep-mask of target features from the (N, T, 2*ENTRIES) slot bits (layout of
    envs/priors.py: per body 6 translation then 12 rotation features, root 3 + 2, then time)."""
    from tasktokens.envs.priors import BODY_FEATURES, CONDITIONABLE_BODIES

    n, t = visible.shape
    bodies = len(CONDITIONABLE_BODIES)
    s = slots.view(n, t, ENTRIES, 2)
    per_body = torch.cat((s[:, :, :bodies, :1].expand(-1, -1, -1, 6), s[:, :, :bodies, 1:].expand(-1, -1, -1, 12)), -1)
    root = torch.cat((s[:, :, bodies, :1].expand(-1, -1, 3), s[:, :, bodies, 1:].expand(-1, -1, 2)), -1)
    keep = torch.cat((per_body.reshape(n, t, bodies * BODY_FEATURES), root, visible.unsqueeze(-1)), -1)
    return keep
