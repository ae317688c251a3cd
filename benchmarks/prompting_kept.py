"""Multi-modal prompting kept? Each policy (a Task Tokens run, a fine-tune run of the same task, and
the J.C.-only baseline) is run with each text prompt written into the BFM's text slot; the speeds
(and, for the turning prompt, the yaw rate) it makes show whether the prompt still acts. Task
Tokens' BFM is frozen, so its prompts should still act; the fine-tuned BFM's may not.

    python benchmarks/prompting_kept.py runs/strike_task_tokens/checkpoint.pt runs/strike_finetune/checkpoint.pt --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import torch

from tasktokens.bench import write_results
from tasktokens.cli import POSITIVE
from tasktokens.training.prompting import PROMPTS, prompt_response
from tasktokens.training.task_tokens import load_eval_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="*", help="tasktokens train checkpoints with a BFM (task_tokens, finetune)")
    parser.add_argument("--jc", default=None, metavar="TASK", help="also the J.C.-only baseline on TASK")
    parser.add_argument("--bfm", default=None, help="BFM checkpoint (default: the one trained with / shipped)")
    parser.add_argument("--envs", type=POSITIVE, default=16)
    parser.add_argument("--steps", type=POSITIVE, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if not args.checkpoint and not args.jc:
        parser.error("give CHECKPOINTs and/or --jc TASK")
    start = time.perf_counter()
    lines = ["| policy | " + " | ".join(f"'{p}'" for p in PROMPTS) + " | speed spread |", "|---|" + "---|" * (len(PROMPTS) + 1)]
    for checkpoint, jc in [(c, None) for c in args.checkpoint] + ([(None, args.jc)] if args.jc else []):
        policy = load_eval_policy(checkpoint, jc, args.bfm)
        actor, task, method, priors, _ = policy
        if method == "ppo":
            raise SystemExit(f"{checkpoint}: PPO from scratch has no BFM to prompt")
        cells, speeds = [], []
        for prompt in PROMPTS:
            env = policy.eval_env(args.envs, args.seed, priors="jc+text" if priors == "jc" else priors)
            r = prompt_response(actor, env, prompt, args.steps)
            speeds.append(r["speed"])
            cells.append(f"{r['speed']:.2f} m/s, {r['yaw_rate']:.2f} rad/s, {r['fell']:.0%} fell")
        lines.append(f"| {task} / {method} | " + " | ".join(cells) + f" | {max(speeds) - min(speeds):.2f} m/s |")
        print(lines[-1], flush=True)
    table = "\n".join(lines)
    print(table)
    if args.results:
        details = (f"{args.envs} eval envs x {args.steps} steps per prompt, seed {args.seed}; the prompt's embedding "
                   "shown in the text slot at every step, the task's J.C. prior as trained; mean planar root speed, "
                   "mean |yaw rate|, envs that fell")
        flags = " ".join(args.checkpoint) + (f" --jc {args.jc}" if args.jc else "")
        write_results(args.results, "prompting_kept", "Prompting kept: text prompts on trained policies",
                      f"python benchmarks/prompting_kept.py {flags} --results {args.results}", details,
                      time.perf_counter() - start, table)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
