import pytest
import torch

from tasktokens.envs import make_env
from tasktokens.modules.actors import make_critic, make_finetune_actor, make_task_token_actor
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel

TINY = BFMConfig.tiny()


@pytest.mark.parametrize("priors", ["none", "jc"])
def test_task_token_actor_trains_only_the_task_encoder(motion, priors):
    env = make_env("direction", 4, seed=0, priors=priors, motion=motion)
    torch.manual_seed(0)
    bfm = BehaviorFoundationModel(TINY).freeze()
    actor = make_task_token_actor(env, bfm, hidden=(16,))
    critic = make_critic(env, hidden=(16,))
    td = actor(env.reset())
    assert {"action", "action_log_prob", "loc", "scale"} <= set(td.keys())
    assert ("tokens", "task") not in td.keys(True)  # intermediate tokens are not kept
    torch.testing.assert_close(td["scale"], torch.full_like(td["scale"], torch.tensor(-2.9).exp().item()))
    before = {k: v.clone() for k, v in bfm.state_dict().items()}
    trainable = [p for p in actor.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(trainable, lr=1e-2)
    actor.train()
    assert not bfm.training
    for _ in range(3):
        out = actor(env.reset())
        loss = (out["loc"] ** 2).sum() + critic(out)["state_value"].sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert all(torch.equal(v, before[k]) for k, v in bfm.state_dict().items())
    encoder = actor.module[0].module[0].module
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.net.parameters())


def test_bfm_actors_take_their_exploration_noise_from_log_std(motion):
    env = make_env("direction", 4, seed=0, priors="jc", motion=motion)
    torch.manual_seed(0)
    bfm = BehaviorFoundationModel(TINY).freeze()
    td = make_task_token_actor(env, bfm, hidden=(16,), log_std=-4.0)(env.reset())
    torch.testing.assert_close(td["scale"], torch.full_like(td["scale"], torch.tensor(-4.0).exp().item()))
    expected = torch.distributions.Normal(td["loc"], td["scale"]).log_prob(td["action"]).sum(-1)
    torch.testing.assert_close(td["action_log_prob"], expected)


def test_parameter_ratio_with_the_paper_bfm(motion):
    env = make_env("direction", 1, seed=0, motion=motion)
    bfm = BehaviorFoundationModel(BFMConfig.paper())
    finetune = sum(p.numel() for p in make_finetune_actor(env, bfm).parameters() if p.requires_grad)
    tokens = sum(p.numel() for p in make_task_token_actor(env, bfm.freeze()).parameters() if p.requires_grad)
    assert tokens == 199_936  # the paper's ~200k: (3 + 6) -> 256 -> 256 -> 512
    # Our paper-size BFM has 15.9M parameters, not MaskedMimic's 25M (no history, object or terrain
    # tokens; a sparser posterior input), so the ratio is 1.24%, not the paper's < 1%.
    assert tokens / finetune < 0.0125
    cpu = BehaviorFoundationModel(BFMConfig())  # the CPU default: 101,248 of 2,121,628 = 4.8%
    cpu_finetune = sum(p.numel() for p in make_finetune_actor(env, cpu).parameters() if p.requires_grad)
    cpu_tokens = sum(p.numel() for p in make_task_token_actor(env, cpu.freeze()).parameters() if p.requires_grad)
    assert cpu_tokens / cpu_finetune < 0.05


def test_actor_builders_check_the_bfm_state(motion):
    env = make_env("direction", 1, seed=0, motion=motion)
    with pytest.raises(ValueError, match="frozen BFM"):
        make_task_token_actor(env, BehaviorFoundationModel(TINY))
    with pytest.raises(ValueError, match="unfrozen"):
        make_finetune_actor(env, BehaviorFoundationModel(TINY).freeze())


def test_baselines(motion):
    from tasktokens.modules.actors import make_jc_actor, make_mlp_actor

    env = make_env("direction", 4, seed=0, priors="jc", motion=motion)
    td = env.reset()
    mlp = make_mlp_actor(env, hidden=(32, 16))
    out = mlp(td.clone())
    assert out["action"].shape == (4, 28) and torch.allclose(out["scale"], torch.tensor(-2.9).exp())
    jc = make_jc_actor(env, BehaviorFoundationModel(TINY))
    assert not any(p.requires_grad for p in jc.parameters())
    assert jc(td.clone())["loc"].shape == (4, 28)
    with pytest.raises(ValueError, match="priors"):
        make_jc_actor(make_env("direction", 1, motion=motion), BehaviorFoundationModel(TINY))


def test_bfm_actors_refuse_an_env_that_rewrites_what_the_bfm_reads(motion):
    from torchrl.envs import VecNorm

    from tasktokens.envs.transforms import FrictionPerturbation
    from tasktokens.modules.actors import make_jc_actor

    bfm = BehaviorFoundationModel(TINY).freeze()
    physics = make_env("direction", 2, priors="jc", motion=motion).append_transform(FrictionPerturbation(0.5))
    make_task_token_actor(physics, bfm)  # a physics transform leaves the observation alone
    normalised = make_env("direction", 2, priors="jc", motion=motion).append_transform(
        VecNorm(in_keys=["observation"], new_api=True))
    for build in (make_task_token_actor, make_jc_actor):
        with pytest.raises(ValueError, match="VecNorm.* rewrites observation, which the frozen BFM reads"):
            build(normalised, bfm)


def test_bfm_actors_refuse_an_env_of_another_actuation(motion, tiny_amp_bfm_path):
    """A BFM acts through the gains it was distilled on; its checkpoint names them and the actor
    builders refuse an env with others, naming both."""
    from tasktokens.modules.actors import make_jc_actor
    from tasktokens.modules.bfm import bfm_actuation, load_bfm

    bfm = load_bfm(tiny_amp_bfm_path)
    assert bfm.actuation == bfm_actuation(tiny_amp_bfm_path) == "amp"
    default = make_env("direction", 2, priors="jc", motion=motion)
    for build in (make_task_token_actor, make_jc_actor):
        with pytest.raises(ValueError, match="distilled on the 'amp' actuation; this env has 'deepmimic'"):
            build(default, bfm)
    make_jc_actor(make_env("direction", 2, priors="jc", motion=motion, actuation="amp"), bfm)
