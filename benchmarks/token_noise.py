"""Would exploring in token space move the frozen BFM? (the arm after `token_reach`)

Task Tokens explores with PPO's Gaussian on the BFM's action. The alternative is a Gaussian on the
task token itself, the BFM's mean action executed: its exploration is what a random token does to the
action. At J.C.-only states of a task (the hand-made priors, no task token), for tokens drawn with
per-dimension sigma s: the spread a Gaussian on the token explores with (`token_noise`: the RMS
action difference of two draws over sqrt(2), on the scale of PPO's per-joint sigma), the RMS action
change of a draw against no token (its presence and its content), and the most a token of that norm
can move the action (Adam ascent, `token_reach`, as in `token_reach.py`). PPO's sigma is the scale:
exp(-4) = 0.018, exp(-2.9) = 0.055.

    python benchmarks/token_noise.py --bfm shipped --bfm pretraining/distill_v9/run/student.pt
"""

from __future__ import annotations

import argparse
import time

import torch

from tasktokens.bench import SHIPPED, bfm_label, bfm_path, write_results
from tasktokens.modules.bfm import bfm_inputs
from tasktokens.training.controllability import spread_index, token_noise, token_reach, visited_states

SIGMAS = (0.1, 0.3, 1.0, 3.0)


def jc_states(task: str, bfm: str | None, envs: int, steps: int, states: int):
    """(BFM, its forward arguments at `states` of the J.C.-only rollout's visited states)."""
    _, model, visited = visited_states(None, task, bfm, envs, steps)
    index = spread_index(len(visited), states)
    return model, {k: v[index] for k, v in bfm_inputs(visited).items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bfm", action="append", default=None, help=f"a BFM checkpoint or '{SHIPPED}', repeatable")
    parser.add_argument("--task", default="strike")
    parser.add_argument("--sigma", type=float, action="append", default=None,
                        help=f"per-dimension token sigma, repeatable (default {', '.join(map(str, SIGMAS))})")
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--states", type=int, default=800)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    bfms, sigmas = args.bfm or [SHIPPED], args.sigma or list(SIGMAS)
    if any(not s > 0 for s in sigmas):
        parser.error(f"--sigma must be > 0, got {sigmas}")
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    lines = ["| BFM | token sigma | token norm (state token) | spread | a draw vs none | reach, its norm |",
             "|---|---|---|---|---|---|"]
    for bfm in bfms:
        model, inputs = jc_states(args.task, bfm_path(bfm), args.envs, args.steps, args.states)
        for sigma in sigmas:
            spread, tokens = token_noise(model, inputs, sigma)
            f = token_reach(model, inputs, tokens, norm_scales=(1.0,))
            lines.append(f"| {bfm_label(bfm, model)} | {sigma:g} | {f['token_norm']:.2f} ({f['state_token_norm']:.2f}) "
                         f"| {spread:.3f} | {f['trained']:.3f} | {f['reach_x1']:.3f} |")
            print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.results:
        flags = "".join(f" --bfm {b}" for b in bfms) + "".join(f" --sigma {s:g}" for s in sigmas)
        details = (f"{args.task}'s J.C.-only evaluation env, {args.envs} envs x {args.steps} steps, the mean action, "
                   f"seed 0; {args.states} of the visited states; RMS action change per joint; reach: 60 Adam steps "
                   "of ascent on the change, the token's norm held")
        write_results(args.results, "token_noise", "Exploring in token space: what a random task token does",
                      f"python benchmarks/token_noise.py{flags} --task {args.task} --envs {args.envs} "
                      f"--steps {args.steps} --states {args.states} --results {args.results}",
                      details, time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
