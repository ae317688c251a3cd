"""Success rate of a uniform random policy on every task: the floor any trained policy must beat.

Evaluation envs (make_env(..., eval=True): 300-step episodes, no fall termination, Strike's episode
ends when the box is down), uniform random
actions in [-1, 1], until at least --windows success windows have closed per task.

    python benchmarks/random_policy_success.py --windows 256 --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import torch

from tasktokens import keys
from tasktokens.bench import write_results
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.tasks import TASKS


def random_success(task: str, windows: int, num_envs: int, seed: int, motion: MotionLibrary) -> tuple[int, int]:
    env = make_env(task, num_envs, seed=seed, eval=True, motion=motion)
    generator = torch.Generator().manual_seed(seed)
    closed = succeeded = 0
    td = env.reset()
    while closed < windows:
        action = torch.rand(env.action_spec.shape, generator=generator) * 2 - 1
        data, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
        valid = data["next", keys.SUCCESS_VALID]
        closed += int(valid.sum())
        succeeded += int(data["next", keys.SUCCESS][valid].sum())
    return succeeded, closed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=256)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    motion = MotionLibrary()
    lines = ["| task | windows | successes | success rate |", "|---|---|---|---|"]
    for task in (t for t in TASKS if t != "upright"):
        succeeded, closed = random_success(task, args.windows, args.envs, args.seed, motion)
        lines.append(f"| {task} | {closed} | {succeeded} | {100 * succeeded / closed:.1f}% |")
        print(lines[-1], flush=True)
    if args.results:
        command = (f"python benchmarks/random_policy_success.py --windows {args.windows} --envs {args.envs} "
                   f"--seed {args.seed} --results {args.results}")
        details = "eval envs (300-step episodes, no fall termination, Strike ends at the strike), uniform random actions"
        write_results(args.results, "random_policy_success", "Random-policy success (the floor a trained policy must beat)",
                      command, details, time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
