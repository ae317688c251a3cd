import torch

from tasktokens.envs import make_env
from tasktokens.envs.priors import NEAR_STEPS, TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT_MASK
from tasktokens.training.masking import TargetMasker


def test_masks_hide_features_and_follow_the_probabilities(motion):
    env = make_env("tracking", 512, seed=0, priors="jc+text", motion=motion)
    td = env.reset()
    assert td[TARGET_MASK].all()
    masker = TargetMasker(512, torch.Generator().manual_seed(0))
    out = masker(td.clone())
    visible, slots = out[TARGET_MASK], out[TARGET_SLOTS]
    assert 0.35 < visible[:, NEAR_STEPS].float().mean() < 0.65  # the far target, shown half the time
    assert 0.35 < out[TEXT_MASK].float().mean() < 0.65
    hidden_tokens = ~visible
    assert (out[TARGETS][hidden_tokens] == 0).all() and not slots[hidden_tokens].any()
    # a hidden slot's features are zero; the time feature stays for visible tokens
    pelvis_translation = slots[..., 0]
    assert (out[TARGETS][..., :6][~pelvis_translation] == 0).all()
    assert (out[TARGETS][..., -1][visible] > 0).all()


def test_choices_repeat_and_are_redrawn_at_episode_starts():
    masker = TargetMasker(64, torch.Generator().manual_seed(0), repeat=1.0)
    before = masker.slots.clone()
    masker.redraw(torch.zeros(64, dtype=torch.bool))
    assert torch.equal(masker.slots, before)
    start = torch.zeros(64, dtype=torch.bool)
    start[:32] = True
    masker.redraw(start)
    assert torch.equal(masker.slots[32:], before[32:]) and not torch.equal(masker.slots[:32], before[:32])


def test_full_body_conditioning_is_drawn_with_its_probability():
    n = 4096
    masker = TargetMasker(n, torch.Generator().manual_seed(0), full_visible=0.2)
    full = masker.slots.flatten(1).all(-1).float().mean()
    assert 0.17 < full < 0.23  # the random subsets alone would show every slot with prob (1/3)^13
    assert not TargetMasker(n, torch.Generator().manual_seed(0), full_visible=0.0).slots.flatten(1).all(-1).any()
