"""Where one PPO update's time goes, op by op: Task Tokens on the shipped BFM beside the PPO MLP.

    python benchmarks/update_profile.py --threads 1 --rows 12 --results benchmarks/RESULTS.md

One batch is collected (Direction with J.C. priors for Task Tokens, without for PPO; 64 envs x 32
steps), then `training/ppo.py`'s update (GAE and 4 epochs of 512 with Adam) runs on it: warm-up,
three timed runs (their median), one under the profiler's FLOP count (matmuls and attention) and
one under torch.profiler for the share inside torch ops (the rest is Python: tensordict, torchrl's
loss, the replay buffer) and the ops with the most self CPU time. Then the same Task Tokens update
with the BFM's own batch-first layers (`modules/bfm.py`) against nn.TransformerEncoderLayer's
forward, in alternation (`--rounds`) so that both meet the same machine load: the median of each.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.profiler import ProfilerActivity, profile
from torchrl.envs.utils import ExplorationType, set_exploration_type

import tasktokens.modules.bfm as bfm_module
from tasktokens.bench import write_results
from tasktokens.envs import make_env
from tasktokens.modules import load_bfm, make_critic, make_mlp_actor, make_task_token_actor
from tasktokens.objectives import make_gae, make_ppo_loss
from tasktokens.training.ppo import minibatch_buffer, ppo_update
from tasktokens.training.task_tokens import TaskTokensConfig


def collect(env, actor, steps: int):
    """One rollout of `steps` steps from a reset, sampled as training samples it."""
    td, rollout = env.reset(), []
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(steps):
            data, td = env.step_and_maybe_reset(actor(td))
            rollout.append(data)
    return torch.stack(rollout, dim=1)


def one_update(method: str, config: TaskTokensConfig):
    """A function running one PPO update of `method` on one collected batch (warmed up)."""
    # PPO from scratch runs on the shipped BFM's humanoid too, as in `tasktokens train`
    env = make_env("direction", config.num_envs, seed=0, priors="jc" if method == "task_tokens" else "none",
                   actuation=bfm_module.bfm_actuation())
    actor = (make_task_token_actor(env, load_bfm(), config.encoder_hidden, log_std=config.bfm_log_std)
             if method == "task_tokens" else make_mlp_actor(env, config.mlp_hidden))
    critic = make_critic(env, config.critic_hidden)
    actor.eval(), critic.eval()
    data = collect(env, actor, config.ppo.frames_per_batch // config.num_envs)
    env.close()
    loss, gae = make_ppo_loss(actor, critic), make_gae(critic)
    params = [p for m in (actor, critic) for p in m.parameters() if p.requires_grad]
    optimizer, buffer = torch.optim.Adam(params, lr=config.ppo.lr), minibatch_buffer(config.ppo)

    def update() -> None:
        ppo_update(data.clone(), gae, loss, optimizer, buffer, config.ppo)

    update()
    return update


def layer_paths(config: TaskTokensConfig, rounds: int) -> dict[str, float]:
    """Median seconds of one Task Tokens update with each layer path, timed in alternation."""
    update, ours = one_update("task_tokens", config), bfm_module._encoder_layer
    times: dict[str, list[float]] = {"ours": [], "torch": []}
    try:
        for _ in range(rounds):
            for name, path in (("ours", ours), ("torch", bfm_module.torch_encoder_layer)):
                bfm_module._encoder_layer = path
                start = time.perf_counter()
                update()
                times[name].append(time.perf_counter() - start)
    finally:
        bfm_module._encoder_layer = ours
    return {name: statistics.median(values) for name, values in times.items()}


def profile_update(method: str, config: TaskTokensConfig, rows: int) -> tuple[float, float, float, list]:
    """(update wall s without the profiler, share of the profiled update in torch ops, its GFLOP in
    matmuls as torch counts them, [(op, self CPU s, calls)] for the top `rows` ops)."""
    update = one_update(method, config)
    walls = []
    for _ in range(3):
        start = time.perf_counter()
        update()
        walls.append(time.perf_counter() - start)
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as counted:
        update()
    flops = sum(e.flops for e in counted.key_averages() if e.flops)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        start = time.perf_counter()
        update()
        profiled = time.perf_counter() - start
    events = [e for e in prof.key_averages() if not e.key.startswith("ProfilerStep")]
    in_ops = sum(e.self_cpu_time_total for e in events) / 1e6
    top = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:rows]
    return (statistics.median(walls), in_ops / profiled, flops / 1e9,
            [(e.key, e.self_cpu_time_total / 1e6 / profiled, e.count) for e in top])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rows", type=int, default=12, help="ops listed per method")
    parser.add_argument("--rounds", type=int, default=5, help="alternated rounds of the layer-path comparison")
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start, config, sections = time.perf_counter(), TaskTokensConfig(), []
    for method in ("task_tokens", "ppo"):
        wall, share, gflop, top = profile_update(method, config, args.rows)
        lines = [f"**{method}**: one update {wall:.2f} s (median of 3), {100 * share:.0f}% of it inside torch ops; "
                 f"{gflop:.1f} GFLOP in matmuls ({gflop / wall:.0f} GFLOP/s)",
                 "", "| op | share of the update's self CPU time | calls |", "|---|---|---|"]
        lines += [f"| `{name}` | {100 * share_of:.1f}% | {calls:,} |" for name, share_of, calls in top]
        sections.append("\n".join(lines))
        print(sections[-1], flush=True)
    paths = layer_paths(config, args.rounds)
    sections.append(f"**BFM layers** (one Task Tokens update, median of {args.rounds} alternated rounds): the BFM's "
                    f"batch-first layers {paths['ours']:.2f} s, nn.TransformerEncoderLayer's forward "
                    f"{paths['torch']:.2f} s: {paths['torch'] / paths['ours']:.2f}x")
    print(sections[-1], flush=True)
    if args.results:
        command = (f"python benchmarks/update_profile.py --threads {args.threads} --rows {args.rows} "
                   f"--rounds {args.rounds} --results {args.results}")
        details = ("Direction, 64 envs x 32 steps, 4 epochs of 512; Task Tokens on the shipped BFM with J.C. "
                   "priors; self CPU time per op over one update")
        write_results(args.results, "update_profile", "One PPO update, op by op (torch.profiler)", command, details,
                      time.perf_counter() - start, "\n\n".join(sections))


if __name__ == "__main__":
    main()
