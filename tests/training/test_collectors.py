"""Collection in worker processes (torchrl's MultiSyncCollector): the workers act with the
trained weights, normalisers included, and a run trains, checkpoints and resumes with them."""

from functools import partial

import pytest
import torch

from tasktokens import keys
from tasktokens.checkpoints import load_checkpoint
from tasktokens.envs import make_env
from tasktokens.modules.actors import make_critic, make_mlp_actor
from tasktokens.training.ppo import PPOConfig, make_collector, train_ppo
from tasktokens.training.task_tokens import train_task

def _direction(n):
    return make_env("direction", n, seed=0)


@pytest.mark.slow  # starts two worker processes (about 5 s)
def test_worker_rollouts_follow_the_trained_weights_and_normalisers():
    env = _direction(4)
    actor = make_mlp_actor(env, (16,)).eval()  # as train_ppo collects: normalisers fixed
    collector = make_collector(env, actor, 64, 128, partial(_direction, 2), workers=2)
    try:
        batches = iter(collector)
        first = next(batches)
        assert first.shape == (4, 16)  # two workers' [2, 16] joined along the env dimension
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(0.3 * torch.randn_like(p))
            for name, buffer in actor.named_buffers():
                if name.endswith("mean"):
                    buffer.add_(0.5)
        collector.update_policy_weights_()
        second = next(batches)
    finally:
        collector.shutdown()
    with torch.no_grad():
        replayed = actor(second.exclude(keys.LOC, keys.SCALE, keys.ACTION, "action_log_prob").clone())
    torch.testing.assert_close(replayed[keys.LOC], second[keys.LOC], atol=1e-4, rtol=1e-4)


@pytest.mark.slow
def test_a_run_with_two_workers_checkpoints_and_resumes(tmp_path):
    env = _direction(4)
    actor, critic = make_mlp_actor(env, (16,)), make_critic(env, (16,))
    config = PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1)
    out = train_ppo(env, actor, critic, config, tmp_path, progress=False, env_factory=partial(_direction, 2),
                    collector_workers=2)
    assert out["frames"] == 128
    record = load_checkpoint(tmp_path / "checkpoint.pt")
    assert record["frames"] == 128 and record["env"] is None  # the workers' envs are not this process's
    longer = PPOConfig(total_frames=192, frames_per_batch=64, minibatch=32, epochs=1)
    out = train_ppo(env, actor, critic, longer, tmp_path, progress=False, env_factory=partial(_direction, 2),
                    collector_workers=2)
    assert out["frames"] == 192


def test_workers_must_share_the_envs_evenly_and_need_a_factory(tmp_path):
    with pytest.raises(ValueError, match=r"collector_workers \(3\) must be >= 1 and divide the env count \(64\)"):
        train_task("direction", "ppo", tmp_path, collector_workers=3)
    env = _direction(2)
    with pytest.raises(ValueError, match="need an env_factory"):
        make_collector(env, make_mlp_actor(env, (8,)), 32, 64, workers=2)
