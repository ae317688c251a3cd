"""Random visibility of the prior tokens during distillation (SPEC section 2, MaskedMimic's scheme
as `envs/masked_mimic/common.py` draws it).

Per env, each step a mask of the target entries (bodies and the root entry) enters at the newest
near token, t+10, and the older masks move one token nearer, so the near window holds the masks of
the last ten steps. The entering mask repeats the previous one with probability 0.98; otherwise it
is redrawn: round(U (max - 1) + 1) entries, max 7 (3 with probability 0.1), each with its
translation slot, its rotation slot or both; with probability `full_visible` every entry with both
slots, so that full-body conditioning is in distribution. With probability 0.1 per step a time gap
starts: no conditioning enters for U{1..11} steps (up to 44 when text or the far target is shown),
which leaves windows with one or a few near tokens, as the tasks' hand-made priors have.

Per episode: the text is shown with probability 0.5; the far target with probability 0.5 (SPEC fix:
the reference code never showed it, so far-target prompts such as Reach's were out of
distribution), with entries drawn as above; and where either is shown, with probability 0.2 the
near tokens stay hidden for the whole episode, so that only the text and the far target condition it.

Ours, beside MaskedMimic's: with probability `jc_pattern` an episode is conditioned instead as the
tasks' J.C. priors condition the BFM (Direction's, `envs/tasks/direction.py`): the t+10 token alone
among the near ones, showing the pelvis (translation and rotation) and the root velocity, and the
far token the pelvis translation. Random masks almost never leave exactly that (the t+10 token alone
needs nine steps of time gap in a row), and on motion set v2 a student distilled without it tracks
8% of the clips from the pelvis alone against 46% from sparse prompts (`pretraining/distill_v3`).
Episodes that the tracking task conditions by a fitted walking prompt (its WALK_PROMPT flag,
`envs/tasks/tracking.py`) get the same slots: the prompt is made for them.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from tasktokens.envs.priors import ENTRIES, NEAR_STEPS, TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT, TEXT_MASK, feature_mask
from tasktokens.envs.tasks.direction import jc_slots
from tasktokens.envs.tasks.tracking import WALK_PROMPT

FEW_ENTRIES = (3, 0.1)  # (at most this many entries, with this probability) when a mask is redrawn
GAP_STEPS = 11  # the longest time gap, in steps
LONG_GAP_STEPS = 44  # ... when long-horizon conditioning (text, far target) is shown


class TargetMasker:
    """Applies the random visibility to the ("prior", ...) entries of a batch of envs, in place.
    Call it once per env step: its window of near-token masks moves with time."""

    def __init__(self, num_envs: int, generator: torch.Generator | None = None, repeat: float = 0.98,
                 time_gap: float = 0.1, far_visible: float = 0.5, text_visible: float = 0.5,
                 full_visible: float = 0.1, long_term_only: float = 0.2, jc_pattern: float = 0.0) -> None:
        for name, p in (("repeat", repeat), ("time_gap", time_gap), ("far_visible", far_visible),
                        ("text_visible", text_visible), ("full_visible", full_visible),
                        ("long_term_only", long_term_only), ("jc_pattern", jc_pattern)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        self.num_envs, self.generator = num_envs, generator
        self.repeat, self.time_gap, self.full_visible = repeat, time_gap, full_visible
        self.far_visible, self.text_visible, self.long_term_only = far_visible, text_visible, long_term_only
        self.jc_pattern = jc_pattern
        self.jc = torch.zeros(num_envs, dtype=torch.bool)  # episodes conditioned as the J.C. priors do
        self.entering = torch.zeros(num_envs, ENTRIES, 2, dtype=torch.bool)  # the mask entering at t+10
        self.window = torch.zeros(num_envs, NEAR_STEPS, ENTRIES, 2, dtype=torch.bool)  # t+1 .. t+10
        self.far = torch.zeros(num_envs, ENTRIES, 2, dtype=torch.bool)
        self.gap_left = torch.zeros(num_envs, dtype=torch.long)
        self.text_on = torch.zeros(num_envs, dtype=torch.bool)
        self.near_off = torch.zeros(num_envs, dtype=torch.bool)
        self.start_episodes(torch.ones(num_envs, dtype=torch.bool))

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=self.generator)

    def draw(self, n: int) -> torch.Tensor:
        """(n, ENTRIES, 2) new masks: a random number of entries, each with one slot or both."""
        most = torch.where(self._rand(n) < FEW_ENTRIES[1], FEW_ENTRIES[0], ENTRIES)
        count = torch.round(self._rand(n) * (most - 1) + 1)
        rank = self._rand(n, ENTRIES).argsort(dim=1).argsort(dim=1)  # a random order of the entries
        active = rank < count.unsqueeze(1)
        kind = torch.randint(0, 3, (n, ENTRIES), generator=self.generator)  # translation, rotation, both
        slots = torch.stack((kind != 1, kind != 0), dim=-1) & active.unsqueeze(-1)
        slots[self._rand(n) < self.full_visible] = True
        return slots

    def long_term(self) -> torch.Tensor:
        """(N,) bool: the episode shows long-horizon conditioning (the text or the far target)."""
        return self.text_on | self.far.flatten(1).any(1)

    def start_episodes(self, envs: torch.Tensor) -> None:
        """New per-episode choices and a full window of one new mask for the envs marked (N,) bool."""
        n = int(envs.sum())
        if n == 0:
            return
        self.entering[envs] = self.draw(n)
        self.window[envs] = self.entering[envs].unsqueeze(1)
        self.far[envs] = self.draw(n) & (self._rand(n) < self.far_visible)[:, None, None]
        self.text_on[envs] = self._rand(n) < self.text_visible
        self.near_off[envs] = self.long_term()[envs] & (self._rand(n) < self.long_term_only)
        self.gap_left[envs] = 0
        if self.jc_pattern:  # drawn only when asked, so that the default draws what it always drew
            self.jc[envs] = self._rand(n) < self.jc_pattern

    def advance(self, envs: torch.Tensor) -> None:
        """One step for the envs marked (N,) bool: the window moves and a new mask enters at t+10."""
        redraw = envs & (self._rand(self.num_envs) >= self.repeat)
        if redraw.any():
            self.entering[redraw] = self.draw(int(redraw.sum()))
        gap_starts = envs & (self.gap_left == 0) & (self._rand(self.num_envs) < self.time_gap)
        longest = torch.where(self.long_term(), LONG_GAP_STEPS, GAP_STEPS)
        self.gap_left[gap_starts] = (self._rand(self.num_envs) * longest).long()[gap_starts] + 1
        in_gap = self.gap_left > 0
        self.window[envs] = torch.cat((self.window[envs, 1:], (self.entering & ~in_gap[:, None, None])[envs, None]), 1)
        self.gap_left[envs & in_gap] -= 1

    def __call__(self, td: TensorDictBase, episode_start: torch.Tensor | None = None) -> TensorDictBase:
        """Mask td's prior entries (batch (N,)); episode_start (N,) bool starts new episodes there,
        the other envs move one step on."""
        start = torch.zeros(self.num_envs, dtype=torch.bool) if episode_start is None else episode_start.reshape(-1)
        self.advance(~start)
        self.start_episodes(start)
        near = self.window & ~self.near_off[:, None, None, None]
        slots = torch.cat((near, self.far.unsqueeze(1)), dim=1)
        walk_prompt = td.get(WALK_PROMPT, None)
        jc = self.jc if walk_prompt is None else self.jc | walk_prompt.reshape(-1)
        if jc.any():
            slots[jc] = jc_slots()
        show_targets(td, slots, slots.flatten(2).any(-1))
        text = self.text_on.unsqueeze(1) & td.get(TEXT_MASK)
        td.set(TEXT_MASK, text)
        td.set(TEXT, td.get(TEXT) * text)
        return td


def show_targets(td: TensorDictBase, slots: torch.Tensor, token: torch.Tensor) -> TensorDictBase:
    """Show only the chosen target entries, in place: `slots` (N, ENTRIES, 2) bool (the same for
    every token) or (N, NUM_TARGETS, ENTRIES, 2) picks each entry's translation / rotation slot,
    `token` (N, NUM_TARGETS) bool the target tokens. Hidden slots get zero features and a token with
    no slot left is masked, as in the env's own priors."""
    shown = (slots.unsqueeze(1) if slots.dim() == 3 else slots) & token[..., None, None]
    visible = token & shown.flatten(2).any(-1) & td.get(TARGET_MASK)
    shown = shown.flatten(2) & td.get(TARGET_SLOTS) & visible.unsqueeze(-1)
    td.set(TARGET_SLOTS, shown)
    td.set(TARGET_MASK, visible)
    td.set(TARGETS, td.get(TARGETS) * feature_mask(shown, visible).to(td.get(TARGETS).dtype))
    return td
