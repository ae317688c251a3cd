"""How much of the room a frozen BFM leaves a task token did training use?

For each trained Task Tokens checkpoint: its policy's own evaluation rollout (N envs, the mean
action), then at a sample of the visited states, and at those where every prior token is hidden
(Strike's phase near the box: the token alone drives the strike), the RMS action change of the
trained token against no token, of a random token of the same norm, and of a token of that norm
(and of 3x it) pushed by gradient ascent to move the action most (training/controllability.py,
`token_reach`). PPO's exploration sigma is the scale: exp(-4) = 0.018, exp(-2.9) = 0.055.

    python benchmarks/token_reach.py --policy runs/strike_task_tokens/checkpoint.pt \
      --policy RUN/checkpoint.pt --bfm shipped --bfm pretraining/distill_v9/run/student.pt
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict.nn import TensorDictModuleBase

from tasktokens import keys
from tasktokens.bench import SHIPPED, bfm_path, write_results
from tasktokens.modules.bfm import bfm_inputs
from tasktokens.training.controllability import spread_index, token_reach, visited_states
from tasktokens.training.ppo import read_training_checkpoint

MAX_STATES = 1500


def policy_reach(checkpoint: str, bfm: str | None, envs: int, steps: int) -> dict[str, dict[str, float]]:
    """{"priors hidden": figures, "all": figures} for one Task Tokens checkpoint."""
    method = read_training_checkpoint(checkpoint)["metadata"].get("method")
    if method != "task_tokens":
        raise ValueError(f"{checkpoint} is a {method} run; token reach needs a task_tokens one")
    actor, model, visited = visited_states(checkpoint, None, bfm, envs, steps)
    encoder = next(m for m in actor.modules() if isinstance(m, TensorDictModuleBase) and keys.TASK_TOKENS in m.out_keys)
    inputs = bfm_inputs(visited)
    hidden = ~inputs["target_mask"].flatten(1).any(-1) & ~inputs["text_mask"].flatten(1).any(-1)
    out = {}
    for name, rows in (("priors hidden", hidden), ("all", torch.ones_like(hidden))):
        index = torch.nonzero(rows).flatten()
        if not len(index):
            continue
        index = index[spread_index(len(index), MAX_STATES)]
        with torch.no_grad():
            tokens = encoder(visited[index].clone()).get(keys.TASK_TOKENS)
        figures = token_reach(model, {k: v[index] for k, v in inputs.items()}, tokens)
        out[name] = {"states": float(len(index)), "share": rows.float().mean().item(), **figures}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", action="append", required=True, help="Task Tokens checkpoint, repeatable")
    parser.add_argument("--bfm", action="append", default=None,
                        help=f"the BFM of each --policy, in order ('{SHIPPED}' or none given: the shipped one)")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    bfms = args.bfm or [SHIPPED] * len(args.policy)
    if len(bfms) != len(args.policy):
        parser.error(f"give one --bfm per --policy ({len(args.policy)}), or none for the shipped BFM; got {len(bfms)}")
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    lines = ["| policy | BFM | states | share | token norm (state token) | trained vs none | random of its norm "
             "| reach, its norm | reach, 3x its norm |", "|---|---|---|---|---|---|---|---|---|"]
    for policy, bfm in zip(args.policy, bfms):
        for name, f in policy_reach(policy, bfm_path(bfm), args.envs, args.steps).items():
            lines.append(f"| {policy} | {bfm} | {name}, {f['states']:.0f} | {f['share']:.0%} | {f['token_norm']:.2f} "
                         f"({f['state_token_norm']:.2f}) | {f['trained']:.3f} | {f['random']:.3f} | "
                         f"{f['reach_x1']:.3f} | {f['reach_x3']:.3f} |")
        print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.results:
        flags = "".join(f" --policy {p}" for p in args.policy) + "".join(f" --bfm {b}" for b in bfms)
        details = (f"each policy's evaluation env, {args.envs} envs x {args.steps} steps, the mean action, seed 0; "
                   f"at most {MAX_STATES} of the visited states per row; RMS action change per joint; reach: 60 Adam "
                   "steps of ascent on the change, the token's norm held")
        write_results(args.results, "token_reach", "How far a task token moves the frozen BFM, and how far it could",
                      f"python benchmarks/token_reach.py{flags} --envs {args.envs} --steps {args.steps} "
                      f"--results {args.results}", details, time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
