"""A stock torchrl PPO loop (the shape of torchrl's sota-implementations/ppo/ppo_mujoco.py) with
Task Tokens plugged in: only the env, actor and critic lines are tasktokens', and the line that
feeds the critic's value normaliser its targets once a batch (torchrl's ClipPPOLoss and GAE do not
update it; without that line the critic is a plain, unnormalised one).

    python examples/torchrl_ppo_loop.py --frames 500000
"""

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from tasktokens.envs import make_env  # tasktokens
from tasktokens.modules import load_bfm, make_critic, make_task_token_actor  # tasktokens

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--frames", type=int, default=500_000, help="frames to train")
parser.add_argument("--envs", type=int, default=64, help="training envs (32 steps each per batch)")
parser.add_argument("--bfm", default=None, help="a BFM checkpoint (default: the shipped one)")
args = parser.parse_args()
frames_per_batch, minibatch, epochs = args.envs * 32, min(512, args.envs * 32), 4

bfm = load_bfm(args.bfm)  # tasktokens
env = make_env("direction", args.envs, seed=0, priors="jc", actuation=bfm.actuation)  # tasktokens: the BFM's humanoid
actor = make_task_token_actor(env, bfm, log_std=-4.0)  # tasktokens
critic = make_critic(env, hidden=(512, 512))  # tasktokens
value_norm = critic.module  # tasktokens: the critic's value normaliser (NormalizedValue), fed the targets below

collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=args.frames)
buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(),
                                batch_size=minibatch)
advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False)
loss_module = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, critic_coeff=1.0,
                          loss_critic_type="l2", normalize_advantage=True)
optim = torch.optim.Adam(loss_module.parameters(), lr=1e-4)  # the frozen BFM has no grad: Adam skips it

bar = tqdm(total=args.frames)
for data in collector:
    for epoch in range(epochs):
        with torch.no_grad():
            advantage(data)
        if epoch == 0:
            value_norm.update_targets(data["value_target"])  # tasktokens: value normalisation, once a batch
        buffer.extend(data.reshape(-1))
        for batch in buffer:
            losses = loss_module(batch)
            loss = losses["loss_objective"] + losses["loss_critic"]
            optim.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 50.0)
            optim.step()
    collector.update_policy_weights_()
    bar.update(data.numel())
    bar.set_postfix(reward=f"{data['next', 'reward'].mean():.3f}")
collector.shutdown()
print(f"done: {args.frames} frames, last batch reward/step {data['next', 'reward'].mean():.3f}, value "
      f"normalisation over {int(value_norm.targets.count)} targets (mean {float(value_norm.targets.mean):.3f})")
