"""The naturalness score: the clips' own motion scores 0, motion away from them scores more, and
windows never join two episodes."""

import pytest
import torch

from tasktokens.envs import MotionLibrary, make_env
from tasktokens.training.naturalness import NaturalnessReference, clip_observations, windows
from tasktokens.training.task_eval import evaluate_task


@pytest.fixture(scope="module")
def reference():
    return NaturalnessReference(MotionLibrary(["walk", "run"]))


def test_windows_are_runs_of_consecutive_steps():
    seq = torch.arange(10.0).reshape(5, 2)
    w = windows(seq, 3)
    assert w.shape == (3, 6) and w[0].tolist() == [0, 1, 2, 3, 4, 5] and w[2].tolist() == [4, 5, 6, 7, 8, 9]
    assert windows(seq[:2], 3).shape == (0, 6)  # too short for one window


def test_the_clips_own_motion_scores_zero_and_perturbed_motion_more(reference):
    walk = clip_observations(MotionLibrary(["walk"], mirror=False))[0]
    assert reference.score([walk]) == pytest.approx(0.0, abs=1e-3)
    small, large = (reference.score([walk + s * torch.randn_like(walk) * reference.std]) for s in (0.1, 1.0))
    assert 0 < small < large


def test_windows_do_not_cross_episodes(reference):
    walk = clip_observations(MotionLibrary(["walk"], mirror=False))[0]
    run = clip_observations(MotionLibrary(["run"], mirror=False))[0]
    apart = reference.score([walk[:40], run[:40]])
    assert apart == pytest.approx(0.0, abs=1e-3)  # each a clip's own motion; joined, the seam would not be
    assert reference.score([torch.cat([walk[:40], run[:40]])]) > apart
    with pytest.raises(ValueError, match="no window"):
        reference.score([walk[:2]])


def test_evaluate_task_reports_it(reference, tiny_bfm_path):
    from tasktokens.training.task_tokens import load_eval_policy

    actor, *_ = load_eval_policy(None, "direction", tiny_bfm_path)
    result = evaluate_task(actor, make_env("direction", 2, seed=0, eval=True, priors="jc", max_episode_steps=20),
                           naturalness=reference)
    assert result["naturalness"] > 0
