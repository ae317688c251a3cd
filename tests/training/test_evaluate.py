import math

import pytest
import torch

from tasktokens.envs import MotionLibrary
from tasktokens.envs.tasks.tracking import TrackingTask
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, load_bfm
from tasktokens.training.evaluate import bfm_policy, evaluate_tracking, summary, zero_shot_walk

TINY = BFMConfig.tiny()


@pytest.fixture(scope="module")
def two_clips():
    return MotionLibrary(["walk", "kick"], mirror=False)


def test_every_clip_is_played_from_its_start(two_clips):
    torch.manual_seed(0)
    results = evaluate_tracking(bfm_policy(BehaviorFoundationModel(TINY).eval(), "sparse"), two_clips, max_steps=40)
    assert [r["clip"] for r in results] == ["walk", "kick"]
    for r in results:
        assert 1 <= r["steps"] <= r["clip_steps"] <= 40 and r["mean_error_cm"] >= 0
        assert not r["success"]  # an untrained BFM falls off the reference
    s = summary(results)
    assert s["success"] == 0.0 and s["locomotion_success"] == 0.0 and math.isnan(s["mean_error_cm_where_success"])


def test_reference_following_policy_tracks_the_start_of_a_clip(two_clips):
    """Playing the reference action keeps the humanoid on the walk for a few steps (< 0.5 m off)."""
    results = evaluate_tracking(lambda td: td["task", "ref_action"], two_clips, max_steps=5)
    assert results[0]["success"] and results[0]["mean_error_cm"] < 10


def test_a_resynced_evaluation_goes_on_past_a_drift_and_still_fails_a_fall(two_clips):
    """Open-loop reference actions drift off the walk within a second: with resync the episode goes
    on from the nearest library frame (longer, resyncs counted) until the humanoid falls, a failure."""
    def reference(td):
        return td["task", "ref_action"]

    (plain, _), (synced, _) = (evaluate_tracking(reference, two_clips, 60, resync=r) for r in (False, True))
    assert plain["resyncs"] == 0 and synced["resyncs"] > 0 and synced["steps"] > plain["steps"]
    assert not synced["success"] and synced["steps"] < 60  # it fell: kept up it would have been a success


def test_zero_shot_prompting_runs():
    assert isinstance(zero_shot_walk(BehaviorFoundationModel(TINY).eval(), steps=5, num_envs=2), float)


def test_bad_conditioning_and_drift_are_refused():
    with pytest.raises(ValueError, match="conditioning"):
        bfm_policy(BehaviorFoundationModel(TINY), "telepathic")
    with pytest.raises(ValueError, match="drift"):
        TrackingTask(drift=0.0)


def _untrained_bfm_and_first_state(motion):
    """A seeded tiny BFM in eval mode and the first state of two tracking envs on `motion`."""
    from tasktokens.envs import make_env

    torch.manual_seed(0)
    bfm = BehaviorFoundationModel(TINY).eval()
    return bfm, make_env(TrackingTask(motion), 2, priors="jc", motion=motion).reset()


def test_sparse_conditioning_hides_the_other_bodies_features(two_clips):
    """Under sparse conditioning, what a foot's targets say cannot change the action."""
    from tasktokens.envs.priors import BODY_FEATURES, CONDITIONABLE_BODIES, TARGETS

    bfm, td = _untrained_bfm_and_first_state(two_clips)
    foot = CONDITIONABLE_BODIES.index("right_foot") * BODY_FEATURES
    moved = td.clone()
    moved.get(TARGETS)[..., foot : foot + 6] += 1.0  # the foot's translation features
    sparse, full = bfm_policy(bfm, "sparse"), bfm_policy(bfm, "full")
    assert torch.equal(sparse(td), sparse(moved))
    assert not torch.equal(full(td), full(moved))


def test_pelvis_t10_conditioning_shows_one_token_only(two_clips):
    """Direction's J.C. pattern: the pelvis in the t+10 token; the other near tokens are hidden."""
    from tasktokens.envs.priors import NEAR_STEPS, TARGETS

    bfm, td = _untrained_bfm_and_first_state(two_clips)
    policy = bfm_policy(bfm, "pelvis_t+10")
    earlier, last = td.clone(), td.clone()
    earlier.get(TARGETS)[:, NEAR_STEPS - 2, :6] += 1.0  # the pelvis translation at t+9
    last.get(TARGETS)[:, NEAR_STEPS - 1, :6] += 1.0  # ... at t+10
    assert torch.equal(policy(td), policy(earlier))
    assert not torch.equal(policy(td), policy(last))


def test_the_posterior_latent_sees_the_future_that_the_prompt_hides(two_clips):
    """latent="posterior" acts as distillation's rollouts do, on the whole unmasked future."""
    from tasktokens.envs.priors import BODY_FEATURES, CONDITIONABLE_BODIES, TARGETS

    bfm, td = _untrained_bfm_and_first_state(two_clips)
    foot = CONDITIONABLE_BODIES.index("right_foot") * BODY_FEATURES
    moved = td.clone()
    moved.get(TARGETS)[:, 3, foot : foot + 6] += 1.0  # hidden from the pelvis_t+10 prompt
    prior, posterior = bfm_policy(bfm, "pelvis_t+10"), bfm_policy(bfm, "pelvis_t+10", latent="posterior")
    assert torch.equal(prior(td), prior(moved))
    assert not torch.equal(posterior(td), posterior(moved))
    with pytest.raises(ValueError, match="latent must be one of"):
        bfm_policy(bfm, "full", latent="median")

def test_tracking_figures_do_not_depend_on_the_thread_count(motion):
    """Two torch threads sum a matmul in another order than one; the evaluation runs on one."""
    bfm = load_bfm()
    threads = torch.get_num_threads()
    try:
        runs = []
        for n in (1, 2):
            torch.set_num_threads(n)
            runs.append(evaluate_tracking(bfm_policy(bfm, "sparse"), motion, 20, actuation=bfm.actuation))
    finally:
        torch.set_num_threads(threads)
    assert runs[0] == runs[1]  # every clip's error to the last bit
