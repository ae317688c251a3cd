"""End-to-end samples/s of the two pretraining stages on this machine (fresh networks).

    python benchmarks/pretraining_throughput.py --frames 20480 --results benchmarks/RESULTS.md

Stage 1: tracking-expert PPO (64 envs x 32 steps, 4 epochs of 512-sample minibatches, MLP 512-256).
Stage 2: DAgger distillation into the CPU-default BFM (64 envs x 32 steps, 2 epochs).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch

from tasktokens.bench import write_results
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
from tasktokens.modules.expert import make_tracking_critic, make_tracking_expert
from tasktokens.training.distill import DistillConfig, distill
from tasktokens.training.ppo import PPOConfig, train_ppo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20480)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    motion = MotionLibrary()
    lines = ["| stage | frames | seconds | samples/s |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        env = make_env("tracking", args.envs, seed=0, motion=motion)
        actor, critic = make_tracking_expert(env), make_tracking_critic(env)
        out = train_ppo(env, actor, critic, PPOConfig.expert(total_frames=args.frames, frames_per_batch=args.envs * 32),
                        f"{tmp}/ppo", resume=False, progress=False)
        lines.append(f"| 1: expert PPO | {out['frames']} | {out['seconds']:.1f} | {out['frames'] / out['seconds']:,.0f} |")
        print(lines[-1], flush=True)
        env = make_env("tracking", args.envs, seed=0, motion=motion, priors="jc+text")
        out = distill(env, actor, BehaviorFoundationModel(BFMConfig()),
                      DistillConfig(total_frames=args.frames // 2, steps_per_iteration=32), f"{tmp}/distill",
                      resume=False, progress=False)
        lines.append(f"| 2: DAgger into the CPU-default BFM | {out['frames']} | {out['seconds']:.1f} | "
                     f"{out['frames'] / out['seconds']:,.0f} |")
        print(lines[-1], flush=True)
    if args.results:
        command = f"python benchmarks/pretraining_throughput.py --frames {args.frames} --envs {args.envs} --results {args.results}"
        details = f"{args.envs} envs, {torch.get_num_threads()} torch threads, fresh networks, end to end (env, policy, updates)"
        write_results(args.results, "pretraining_throughput", "Pretraining throughput", command, details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
