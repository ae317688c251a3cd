"""The torch thread count on a loaded machine: one Task Tokens PPO update (Direction, J.C. priors,
the CPU defaults: 2,048 frames, 4 epochs of 512, the shipped BFM) timed at 1 thread and at every
core, alone and beside competing processes that each keep one core busy with torch matmuls (as a
second training would).

    python benchmarks/thread_default.py --competitors 1 --results benchmarks/RESULTS.md

Each configuration is timed in alternation for --rounds rounds and its median reported, so that
the ratios compare measurements under the same background load. The point of the table: a
command's `--threads 0` (torch's default, every core) is right on an idle machine and wrong beside
another job; the CLI's advice and the library's default follow from it.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tasktokens.bench import write_results
from tasktokens.envs import make_env
from tasktokens.modules import load_bfm, make_critic, make_task_token_actor
from tasktokens.objectives import make_gae, make_ppo_loss
from tasktokens.training.ppo import minibatch_buffer, ppo_update
from tasktokens.training.task_tokens import TaskTokensConfig


def _busy(stop) -> None:
    """A competing job: one thread of back-to-back matmuls until told to stop."""
    torch.set_num_threads(1)
    a = torch.randn(256, 256)
    while not stop.is_set():
        a = torch.tanh(a @ a)


def _update_setup():
    config = TaskTokensConfig()
    bfm = load_bfm()
    env = make_env("direction", config.num_envs, seed=0, priors="jc", actuation=bfm.actuation)
    actor = make_task_token_actor(env, bfm, config.encoder_hidden, log_std=config.bfm_log_std)
    critic = make_critic(env, config.critic_hidden)
    loss, gae = make_ppo_loss(actor, critic, **config.ppo.loss_settings()), make_gae(critic)
    params = [p for m in (actor, critic) for p in m.parameters() if p.requires_grad]
    optimizer, buffer = torch.optim.Adam(params, lr=1e-4), minibatch_buffer(config.ppo)
    td, rollout = env.reset(), []
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(config.ppo.frames_per_batch // config.num_envs):
            td = actor(td)
            data, td = env.step_and_maybe_reset(td)
            rollout.append(data)
    batch = torch.stack(rollout, dim=1)
    return lambda: ppo_update(batch.clone(), gae, loss, optimizer, buffer, config.ppo)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--competitors", type=int, default=1, help="busy one-thread processes beside the loaded runs")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    cores = os.cpu_count()
    update = _update_setup()
    thread_counts = sorted({1, cores})
    times: dict[tuple[int, int], list[float]] = {}
    for load in (0, args.competitors):
        stop = mp.Event()
        busy = [mp.Process(target=_busy, args=(stop,), daemon=True) for _ in range(load)]
        for p in busy:
            p.start()
        try:
            for _ in range(args.rounds):
                for threads in thread_counts:
                    torch.set_num_threads(threads)
                    update()  # warm the thread pool at this size
                    t0 = time.perf_counter()
                    update()
                    times.setdefault((load, threads), []).append(time.perf_counter() - t0)
        finally:
            stop.set()
            for p in busy:
                p.join()
    lines = ["| competing busy processes | " + " | ".join(f"{t} torch thread{'s' if t > 1 else ''}, s per update"
                                                        for t in thread_counts) + " |",
             "|---|" + "---|" * len(thread_counts)]
    for load in (0, args.competitors):
        lines.append(f"| {load} | " + " | ".join(f"{statistics.median(times[(load, t)]):.2f}" for t in thread_counts)
                     + " |")
    table = "\n".join(lines)
    print(table)
    if args.results:
        write_results(args.results, "thread_default", "Torch threads on a loaded machine (one Task Tokens update)",
                      f"python benchmarks/thread_default.py --competitors {args.competitors} --results {args.results}",
                      f"Direction, J.C. priors, 2,048 frames x 4 epochs of 512, the shipped BFM; median of "
                      f"{args.rounds} rounds in alternation; anything else running on the machine is not controlled",
                      time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
