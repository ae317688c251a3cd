"""Nothing builds a tensor behind the user's back: every tensor the actors, the loss and the
evaluation make follows their input's device. On a CPU-only machine the check runs the code under
torch's "meta" default device: a tensor made without an explicit device lands there, and the
first operation that mixes it with the inputs fails."""

import contextlib

import pytest
import torch

from tasktokens.envs import make_env
from tasktokens.modules import make_critic, make_task_token_actor
from tasktokens.modules.actors import make_finetune_actor, make_jc_actor, make_mlp_actor
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
from tasktokens.objectives import make_ppo_loss
from tasktokens.objectives.ppo import make_gae
from tasktokens.training.task_eval import evaluate_task

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _strict(device: str):
    """On CPU: the "meta" default device, so that an implicit default-device tensor is caught."""
    return torch.device("meta") if device == "cpu" else contextlib.nullcontext()


def _actors(env, device: str):
    bfm = BehaviorFoundationModel(BFMConfig.tiny())
    frozen = BehaviorFoundationModel(BFMConfig.tiny()).freeze()
    actors = {"task_tokens": make_task_token_actor(env, frozen, (16,)), "finetune": make_finetune_actor(env, bfm, (16,)),
              "ppo": make_mlp_actor(env, (16,))}
    if "prior" in env.observation_spec.keys():
        actors["jc_only"] = make_jc_actor(env, frozen)
    return {name: actor.to(device) for name, actor in actors.items()}


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("priors", ["none", "jc"])
def test_actors_and_the_loss_make_their_tensors_on_the_inputs_device(device, priors):
    env = make_env("direction", 2, seed=0, priors=priors, device=device)
    critic = make_critic(env, (16,)).to(device)
    gae = make_gae(critic)
    for name, actor in _actors(env, device).items():
        td = env.reset()
        with _strict(device):
            with torch.no_grad():  # as a collector collects
                data = env.rollout(3, actor, auto_reset=False, tensordict=td)
            assert data["action"].device.type == device, name
            if name == "jc_only":
                continue
            with torch.no_grad():
                gae(data)
            losses = make_ppo_loss(actor, critic)(data.reshape(-1))
            total = sum(v for k, v in losses.items() if k.startswith("loss_"))
            assert total.device.type == device
        total.backward()


@pytest.mark.parametrize("device", DEVICES)
def test_evaluation_makes_its_tensors_on_the_envs_device(device):
    env = make_env("direction", 2, seed=0, eval=True, priors="jc", device=device, max_episode_steps=5)
    actor = _actors(env, device)["task_tokens"]
    with _strict(device):
        result = evaluate_task(actor, env)
    assert result["windows"] >= 0 and 0.0 <= result["fall_rate"] <= 1.0


@pytest.mark.parametrize("device", DEVICES)
def test_a_run_keeps_its_networks_and_update_on_the_device_and_its_envs_on_the_cpu(device, tiny_bfm_path, tmp_path):
    from tasktokens.training.ppo import PPOConfig
    from tasktokens.training.task_tokens import TaskTokensConfig, load_policy, make_networks, train_task

    config = TaskTokensConfig(num_envs=4, encoder_hidden=(16,), critic_hidden=(16,), eval_envs=2, eval_steps=70,
                              ppo=PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1))
    env = make_env("direction", 4, seed=0, priors="jc")
    actor, critic = make_networks("task_tokens", env, config, tiny_bfm_path, device=device)
    assert {p.device.type for p in [*actor.parameters(), *critic.parameters()]} == {device}
    out = train_task("direction", "task_tokens", tmp_path, config, bfm_path=tiny_bfm_path, device=device,
                     progress=False)
    assert out["frames"] == 128 and 0.0 <= out["eval_success_rate"] <= 1.0
    policy, _ = load_policy(tmp_path / "checkpoint.pt", tiny_bfm_path)  # a GPU run's checkpoint loads on the CPU
    assert {p.device.type for p in policy.parameters()} == {"cpu"}
