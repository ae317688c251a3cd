"""How long the frozen BFM stays up on Direction under its J.C. prior, by action noise and turn rate.

J.C.-only (the shipped BFM on Direction's hand-made prior, nothing trained) on the training env
(random goals, resets from the MotionLibrary, fall termination), N envs for a fixed number of
steps. Rows vary the Gaussian noise added to the BFM's action mean (the exploration noise a PPO
actor through the BFM samples with) and the walking prior's turn rate (`priors.TURN_RATE`; 100
rad/s is the instant turn of a straight-line prior). It is why `TaskTokensConfig.bfm_log_std`
and `TURN_RATE` have their values: an actor that falls within seconds gives PPO little to learn
from. Several `--bfm` checkpoints give a column pair each (e.g. one distilled with rollout noise,
`tasktokens pretrain-distill --rollout-log-std`, beside the shipped one).

    python benchmarks/jc_survival.py --results benchmarks/RESULTS.md
    python benchmarks/jc_survival.py --bfm shipped --bfm runs/distill_noise/student.pt
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tasktokens.bench import add_bfm_flag, bfm_label, bfm_names, bfm_path, write_results
from tasktokens.envs import priors
from tasktokens.modules.bfm import load_bfm
from tasktokens.training.controllability import survival

NOISE = (None, -5.0, -4.0, -3.5, -2.9)  # log-std of the action noise; None: the mean action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bfm_flag(parser)
    parser.add_argument("--envs", type=int, default=96)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    names = bfm_names(args)
    bfms = [load_bfm(bfm_path(name)) for name in names]
    rates = (priors.TURN_RATE, 100.0)
    columns = [(name, bfm, rate) for name, bfm in zip(names, bfms) for rate in rates]
    heads = [f"turn rate {rate:g} rad/s" + (f", {name}" if len(bfms) > 1 else "") for name, _, rate in columns]
    lines = ["| action noise (log-std) | " + " | ".join(heads) + " |", "|---|" + "---|" * len(columns)]
    for log_std in NOISE:
        cells = []
        for _, bfm, rate in columns:
            up, life = survival(bfm, args.envs, args.steps, log_std, rate)
            cells.append(f"{up}/{args.envs} up, {life:.0f} steps")
        label = "none (mean action)" if log_std is None else f"{log_std:g} (sigma {np.exp(log_std):.3f})"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.results:
        described = ", ".join(bfm_label(name, bfm) for name, bfm in zip(names, bfms))
        details = (f"J.C.-only on Direction's training env, {args.envs} envs x {args.steps} steps, seed 0: envs "
                   f"never terminated (fall), and mean steps to the first termination (survivors count "
                   f"{args.steps}); BFM {described}. -2.9 is the BFM's own sigma, -4.0 the Task Tokens CPU default")
        flags = "".join(f" --bfm {name}" for name in args.bfm or [])
        write_results(args.results, "jc_survival", "The frozen BFM under its J.C. prior: action noise and turn rate",
                      f"python benchmarks/jc_survival.py{flags} --results {args.results}", details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
