"""Train a Task Token for Direction on the shipped, frozen BFM: the whole job in user code.

    python examples/train_task_token.py --frames 1000000
"""

import argparse

from tasktokens.envs import make_env
from tasktokens.modules import load_bfm, make_critic, make_task_token_actor
from tasktokens.objectives import make_ppo_loss
from tasktokens.training.ppo import PPOConfig, train_ppo
from tasktokens.training.task_eval import evaluate_task

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--frames", type=int, default=1_000_000, help="frames to train (default 1M: about 2 h on 2 cores)")
parser.add_argument("--envs", type=int, default=64, help="training envs (32 steps each per batch)")
parser.add_argument("--eval-envs", type=int, default=64, help="envs of each 300-step evaluation")
parser.add_argument("--bfm", default=None, help="a BFM checkpoint (default: the shipped one)")
parser.add_argument("--run-dir", default="runs/example_direction", help="checkpoint, CSV logs and curves go here")
args = parser.parse_args()

bfm = load_bfm(args.bfm)
env = make_env("direction", args.envs, seed=0, priors="jc", actuation=bfm.actuation)  # J.C. priors: a pelvis path along the goal
eval_env = make_env("direction", args.eval_envs, seed=1, eval=True, priors="jc", actuation=bfm.actuation)
actor = make_task_token_actor(env, bfm, log_std=-4.0)  # only its task encoder trains; the shipped
# BFM falls under its own sigma (-2.9), not under exp(-4) (benchmarks/jc_survival.py)
critic = make_critic(env, hidden=(512, 512))
config = PPOConfig(total_frames=args.frames, frames_per_batch=args.envs * 32, minibatch=min(512, args.envs * 32),
                   lr=1e-4, critic_lr=3e-4, grad_clip=50.0, eval_every_frames=max(args.frames // 4, 1))
result = train_ppo(env, actor, critic, config, args.run_dir, loss=make_ppo_loss(actor, critic),
                   evaluate=lambda: evaluate_task(actor, eval_env))
print(f"{result['frames']} frames in {result['seconds']:.0f} s: "
      f"eval success {result['eval_success_rate']:.1%} over {result['eval_windows']:.0f} windows")
