import torch

from tasktokens.envs import make_env
from tasktokens.modules.actors import make_critic, make_task_token_actor
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
from tasktokens.objectives import make_gae, make_ppo_loss

TINY = BFMConfig.tiny()


def _setup(motion):
    env = make_env("direction", 4, seed=0, motion=motion)
    torch.manual_seed(0)
    bfm = BehaviorFoundationModel(TINY).freeze()
    actor, critic = make_task_token_actor(env, bfm, hidden=(16,)), make_critic(env, hidden=(16,))
    with torch.no_grad():
        data = env.rollout(8, actor, break_when_any_done=False)
        make_gae(critic)(data)
    return bfm, actor, critic, data.reshape(-1)


def test_loss_terms_and_gradients_reach_only_the_task_encoder_and_critic(motion):
    bfm, actor, critic, data = _setup(motion)
    loss = make_ppo_loss(actor, critic)
    out = loss(data)
    assert {"loss_objective", "loss_critic", "loss_bounds"} <= set(out.keys())
    total = out["loss_objective"] + out["loss_critic"] + out["loss_bounds"]
    total.backward()
    assert all(p.grad is None for p in bfm.parameters())
    trainable = [p for p in loss.parameters() if p.requires_grad]
    assert trainable and all(p.grad is not None for p in trainable)


def test_bounds_loss_is_zero_inside_the_range_and_grows_outside(motion):
    bfm, actor, critic, data = _setup(motion)
    loss = make_ppo_loss(actor, critic)
    inside = loss(data)["loss_bounds"]
    with torch.no_grad():
        bfm.decoder[-1].bias.fill_(3.0)  # push mu to ~3
    outside = loss(data)["loss_bounds"]
    assert outside > 10 * 28 * 1.0 and outside > inside


def test_value_loss_lives_in_normalised_units(motion):
    bfm, actor, critic, data = _setup(motion)
    head = critic.module
    head.update_targets(torch.tensor([50.0, 150.0]))  # mean 100, std 50
    assert torch.allclose(head.targets.mean, torch.tensor([100.0])) and torch.allclose(head.std, torch.tensor([50.0]))
    with torch.no_grad():
        data.set("state_value", critic(data.clone()).get("state_value"))  # old == new: no clipping
        data.set("value_target", data.get("state_value") + 25.0)  # half a std above each prediction
    loss = make_ppo_loss(actor, critic)
    assert torch.allclose(loss(data)["loss_critic"], torch.tensor(0.25))  # (0.5 std)^2, not 25^2
    outputs = critic(data.clone()).get("state_value")
    assert torch.allclose(outputs, 100.0 + 50.0 * head.net(data["observation"], data["task", "goal"],
                                                              data["task", "body_pos"]), atol=1e-4)


def test_the_batch_first_bfm_gives_the_loss_and_gradients_of_torchs_transformer(motion, monkeypatch):
    """The BFM's own attention path (modules/bfm.py, for speed) against nn.TransformerEncoderLayer's
    on one PPO batch: the same loss terms and the same task-encoder gradients."""
    import tasktokens.modules.bfm as bfm_module

    bfm, actor, critic, data = _setup(motion)
    loss = make_ppo_loss(actor, critic)
    results = []
    for path in (bfm_module._encoder_layer, bfm_module.torch_encoder_layer):
        monkeypatch.setattr(bfm_module, "_encoder_layer", path)
        loss.zero_grad()
        out = loss(data.clone())
        (out["loss_objective"] + out["loss_critic"] + out["loss_bounds"]).backward()
        grads = [p.grad.clone() for p in actor.parameters() if p.requires_grad]
        results.append(([out[k].detach() for k in ("loss_objective", "loss_critic", "loss_bounds")], grads))
    (ours, our_grads), (theirs, their_grads) = results
    torch.testing.assert_close(ours, theirs)
    torch.testing.assert_close(our_grads, their_grads)
    assert any(g.abs().sum() > 0 for g in our_grads)
