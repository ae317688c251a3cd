import torch

from tasktokens.envs import make_env
from tasktokens.envs.priors import ENTRIES, NEAR_STEPS, TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT_MASK
from tasktokens.envs.tasks import TrackingTask
from tasktokens.envs.tasks.tracking import WALK_PROMPT
from tasktokens.training.masking import TargetMasker


def _steps(masker, td, steps):
    for _ in range(steps):
        out = masker(td.clone())
    return out


def test_masks_hide_features_and_follow_the_probabilities(motion):
    env = make_env("tracking", 512, seed=0, priors="jc+text", motion=motion)
    td = env.reset()
    assert td[TARGET_MASK].all()
    masker = TargetMasker(512, torch.Generator().manual_seed(0))
    out = _steps(masker, td, 5)
    visible, slots = out[TARGET_MASK], out[TARGET_SLOTS]
    assert 0.35 < visible[:, NEAR_STEPS].float().mean() < 0.65  # the far target, shown half the time
    assert 0.35 < out[TEXT_MASK].float().mean() < 0.65
    hidden_tokens = ~visible
    assert (out[TARGETS][hidden_tokens] == 0).all() and not slots[hidden_tokens].any()
    # a hidden slot's features are zero; the time feature stays for visible tokens
    pelvis_translation = slots[..., 0]
    assert (out[TARGETS][..., :6][~pelvis_translation] == 0).all()
    assert (out[TARGETS][..., -1][visible] > 0).all()


def test_masks_move_one_token_nearer_each_step(motion):
    env = make_env("tracking", 64, seed=0, priors="jc+text", motion=motion)
    td = env.reset()
    masker = TargetMasker(64, torch.Generator().manual_seed(0), repeat=0.0, time_gap=0.0)
    before = masker(td.clone())[TARGET_SLOTS][:, :NEAR_STEPS]
    after = masker(td.clone())[TARGET_SLOTS][:, :NEAR_STEPS]
    assert torch.equal(after[:, :-1], before[:, 1:])
    assert not torch.equal(after[:, -1], before[:, -1])  # repeat 0: a new mask entered at t+10


def test_time_gaps_leave_windows_with_few_near_tokens(motion):
    """Direction's J.C. prior shows the pelvis at t+10 only; such windows must occur in training
    (dropping each token with probability 0.1 alone makes them about 1e-8 likely)."""
    n = 512
    env = make_env("tracking", n, seed=0, priors="jc+text", motion=motion)
    td = env.reset()
    masker = TargetMasker(n, torch.Generator().manual_seed(0), long_term_only=0.0)
    counts = torch.cat([masker(td.clone())[TARGET_MASK][:, :NEAR_STEPS].sum(1) for _ in range(40)])
    few = ((counts >= 1) & (counts <= 2)).float().mean()
    assert 0.02 < few < 0.3 and (counts == NEAR_STEPS).float().mean() > 0.15


def test_mask_draws_follow_the_entry_count_rule():
    n = 8192
    masker = TargetMasker(n, torch.Generator().manual_seed(0), full_visible=0.1)
    masks = masker.draw(n)
    entries = masks.any(-1).sum(1)
    # one entry: round(U*6+1) = 1 with prob 1/12 (max 7) and round(U*2+1) = 1 with prob 1/4 (max 3)
    assert abs((entries == 1).float().mean() - 0.9 * (0.9 / 12 + 0.1 / 4)) < 0.015
    full = masks.flatten(1).all(-1).float().mean()
    assert 0.08 < full < 0.12  # every entry with both slots only where full_visible drew it
    assert (entries >= 1).all() and (entries <= ENTRIES).all()


def test_episode_choices_hold_and_are_redrawn_at_episode_starts():
    masker = TargetMasker(64, torch.Generator().manual_seed(0), repeat=1.0, time_gap=0.0)
    window, text, far = masker.window.clone(), masker.text_on.clone(), masker.far.clone()
    masker.advance(torch.ones(64, dtype=torch.bool))
    assert torch.equal(masker.window, window)  # repeat 1, no gap: the same mask keeps entering
    start = torch.zeros(64, dtype=torch.bool)
    start[:32] = True
    masker.start_episodes(start)
    assert torch.equal(masker.window[32:], window[32:]) and not torch.equal(masker.window[:32], window[:32])
    assert torch.equal(masker.text_on[32:], text[32:]) and torch.equal(masker.far[32:], far[32:])


def test_long_term_only_episodes_hide_every_near_token(motion):
    """Only where the text or the far target is shown, so no episode is left unconditioned by it."""
    env = make_env("tracking", 256, seed=0, priors="jc+text", motion=motion)
    td = env.reset()
    masker = TargetMasker(256, torch.Generator().manual_seed(0), long_term_only=1.0)
    out = masker(td.clone())
    long_term = out[TEXT_MASK][:, 0] | out[TARGET_MASK][:, NEAR_STEPS]
    near = out[TARGET_MASK][:, :NEAR_STEPS].any(1)
    assert 0 < long_term.sum() < 256
    assert not near[long_term].any() and near[~long_term].all()  # an episode with nothing else keeps its near tokens


def test_jc_pattern_episodes_are_conditioned_as_directions_jc_prior(motion):
    n = 256
    td = make_env("tracking", n, seed=0, priors="jc+text", motion=motion).reset()
    masker = TargetMasker(n, torch.Generator().manual_seed(0), jc_pattern=0.5)
    out = _steps(masker, td, 3)
    jc = masker.jc
    assert 0.35 < jc.float().mean() < 0.65
    direction = make_env("direction", 1, seed=0, priors="jc").reset()
    for key in (TARGET_SLOTS, TARGET_MASK):
        expected = direction[key].expand(int(jc.sum()), *direction[key].shape[1:])
        assert torch.equal(out[key][jc], expected)
    assert not (out[TARGET_MASK][~jc] == direction[TARGET_MASK]).all(-1).all()  # the others: random masks
    assert not TargetMasker(n, torch.Generator().manual_seed(0)).jc.any()  # off by default


def test_walk_prompt_episodes_keep_directions_jc_slots(motion):
    n = 8
    task = TrackingTask(walk_prompts=1.0)
    td = make_env(task, n, seed=0, priors="jc+text", motion=motion).reset()
    flagged = td[WALK_PROMPT].reshape(-1)
    assert flagged.any() and not flagged.all()  # locomotion and other clips both drawn
    masker = TargetMasker(n, torch.Generator().manual_seed(0))  # no J.C. pattern of its own
    out = _steps(masker, td, 3)
    assert torch.equal(out[TARGET_SLOTS][flagged], td[TARGET_SLOTS][flagged])  # the prompt's slots, unmasked
    assert not torch.equal(out[TARGET_SLOTS][~flagged], td[TARGET_SLOTS][~flagged])
