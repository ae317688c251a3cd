"""Task Tokens training throughput on this machine, split into sim / policy inference / PPO update,
next to the PPO-from-scratch MLP baseline in the same run.

    python benchmarks/task_tokens_throughput.py --iterations 3 --results benchmarks/RESULTS.md

Per method: a split loop (the rollout stepped by hand, each phase timed: the env's step and reset,
the actor's sampling forward, then training/ppo.py's update: GAE and the PPO epochs with Adam) and the end-to-end rate of the
real training loop (torchrl Collector, training/ppo.py) over the same number of frames, and with
`--collector-workers K` also with K collector processes (MultiSyncCollector, each stepping 64 / K
envs). Direction with J.C. priors, the CPU defaults of `tasktokens train` (64 envs x 32 steps, 4
epochs of 512).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from functools import partial

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tasktokens.bench import write_results
from tasktokens.envs import make_env
from tasktokens.modules import (BFMConfig, BehaviorFoundationModel, load_bfm, make_critic, make_mlp_actor,
                                make_task_token_actor)
from tasktokens.modules.bfm import default_bfm_path
from tasktokens.objectives import make_gae, make_ppo_loss
from tasktokens.training.ppo import minibatch_buffer, ppo_update, train_ppo
from tasktokens.training.task_tokens import TaskTokensConfig


def _bfm():
    if default_bfm_path().exists():
        return load_bfm(), "the shipped BFM"
    return BehaviorFoundationModel(BFMConfig()).freeze(), "a fresh CPU-default BFM (none shipped yet)"


def split_rates(env, actor, critic, config: TaskTokensConfig, iterations: int) -> dict[str, float]:
    """Seconds per phase over `iterations` PPO iterations, and the frames they made."""
    ppo = config.ppo
    loss, gae = make_ppo_loss(actor, critic), make_gae(critic)
    params = [p for m in (actor, critic) for p in m.parameters() if p.requires_grad]
    optimizer, buffer = torch.optim.Adam(params, lr=ppo.lr), minibatch_buffer(ppo)
    steps = ppo.frames_per_batch // config.num_envs
    times = {"sim": 0.0, "policy": 0.0, "update": 0.0}
    td = env.reset()
    actor.eval(), critic.eval()
    for _ in range(iterations):
        rollout = []
        for _ in range(steps):
            t0 = time.perf_counter()
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                td = actor(td)
            t1 = time.perf_counter()
            data, td = env.step_and_maybe_reset(td)
            times["policy"] += t1 - t0
            times["sim"] += time.perf_counter() - t1
            rollout.append(data)
        t0 = time.perf_counter()
        ppo_update(torch.stack(rollout, dim=1), gae, loss, optimizer, buffer, ppo)
        times["update"] += time.perf_counter() - t0
    return {**times, "frames": iterations * steps * config.num_envs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--results", default=None)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--collector-workers", type=int, default=1,
                        help="also time the training loop with this many collector processes")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    workers = [1] if args.collector_workers == 1 else [1, args.collector_workers]
    start = time.perf_counter()
    config = TaskTokensConfig()
    bfm, bfm_label = _bfm()
    lines = ["| method | trainable params | sim s | policy s | update s | split-loop frames/s | "
             + " | ".join(f"train_ppo frames/s, {k} collector process{'es' if k > 1 else ''}" for k in workers) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(workers)]
    for method in ("task_tokens", "ppo"):
        priors = "jc" if method == "task_tokens" else "none"
        rates = []
        for k in [0, *workers]:  # 0: the split loop
            end_to_end = k > 0
            env = make_env("direction", config.num_envs, seed=0, priors=priors, actuation=bfm.actuation)
            actor = (make_task_token_actor(env, bfm, config.encoder_hidden, log_std=config.bfm_log_std)
                     if method == "task_tokens"
                     else make_mlp_actor(env, config.mlp_hidden))
            critic = make_critic(env, config.critic_hidden)
            if end_to_end:
                frames = args.iterations * config.ppo.frames_per_batch
                with tempfile.TemporaryDirectory() as tmp:
                    out = train_ppo(env, actor, critic, replace(config.ppo, total_frames=frames), tmp, resume=False,
                                    progress=False, loss=make_ppo_loss(actor, critic), collector_workers=k,
                                    env_factory=partial(make_env, "direction", config.num_envs // k, seed=0,
                                                        priors=priors, actuation=bfm.actuation))
                rates.append(out["frames"] / out["seconds"])
            else:
                split = split_rates(env, actor, critic, config, args.iterations)
                trainable = sum(p.numel() for m in (actor, critic) for p in m.parameters() if p.requires_grad)
            env.close()
        total = split["sim"] + split["policy"] + split["update"]
        lines.append(f"| {method} | {trainable:,} | {split['sim']:.2f} | {split['policy']:.2f} | "
                     f"{split['update']:.2f} | {split['frames'] / total:,.0f} | "
                     + " | ".join(f"{r:,.0f}" for r in rates) + " |")
        print(lines[-1], flush=True)
    table = "\n".join(lines)
    if args.results:
        command = (f"python benchmarks/task_tokens_throughput.py --iterations {args.iterations} --threads {args.threads} "
                   f"--collector-workers {args.collector_workers} --results {args.results}")
        details = (f"Direction, 64 envs x 32 steps, 4 epochs of 512, {torch.get_num_threads()} torch threads; "
                   f"Task Tokens on {bfm_label} (d {bfm.config.width}, {bfm.config.layers} layers); trainable "
                   f"params = actor + critic; {args.iterations} iterations ({args.iterations * config.ppo.frames_per_batch}"
                   " frames) per measurement")
        write_results(args.results, "task_tokens_throughput", "Task Tokens training throughput (frames/s)",
                      command, details, time.perf_counter() - start, table)
    print(table)


if __name__ == "__main__":
    main()
