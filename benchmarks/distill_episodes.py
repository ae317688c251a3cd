"""How long distillation's rollouts last: the states of its own that a student is ever labelled on.

DAgger labels only the states the student reaches before its episode ends, so a student whose
episodes end after a second never learns the states of later seconds, which is where the tasks'
J.C.-only walkers fall (`benchmarks/jc_falls.py`). This rolls a BFM out as distillation does (the
tracking env on the locomotion clips, distillation's masker with the J.C. pattern, walk prompts,
the student's mean on the prior latent plus the paper's action noise) under each end rule of
`TrackingTask`: the drift threshold, the leash, resync. Per BFM and rule: episodes ended, the share
ended by the rule and by a fall (not by the clip's end), the median length and the resyncs per second.

    python benchmarks/distill_episodes.py --bfm pretraining/distill_v6/student.pt --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from tasktokens import keys
from tasktokens.bench import add_bfm_flag, bfm_label, bfm_names, bfm_path, write_results
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.motion import is_locomotion
from tasktokens.envs.tasks.tracking import DRIFT
from tasktokens.modules.bfm import bfm_inputs, load_bfm
from tasktokens.training.distill import student_mean, unmasked_future
from tasktokens.training.masking import TargetMasker

RULES = ((DRIFT, None, False), (DRIFT, 0.1, False), (1.0, 0.1, False), (DRIFT, None, True))  # drift m, leash m, resync
ROLLOUT_LOG_STD = -2.9


@torch.no_grad()
def episode_lengths(bfm, motion: MotionLibrary, drift: float, leash: float | None, resync: bool, num_envs: int,
                    steps: int, walk_prompts: float, jc_pattern: float,
                    log_std: float = ROLLOUT_LOG_STD, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(length in seconds, ended by the rule, ended by a fall) of every episode of `steps` steps of
    rollout (those still running at the end at their length so far), and the resyncs per second."""
    env = make_env("tracking", num_envs, seed=seed, priors="jc+text", motion=motion, actuation=bfm.actuation)
    task = env.base_env.task
    task.drift, task.leash, task.resync, task.walk_prompts = drift, leash, resync, walk_prompts
    generator = torch.Generator().manual_seed(seed)
    masker = TargetMasker(num_envs, generator, jc_pattern=jc_pattern)
    td = env.reset()
    start = torch.ones(num_envs, dtype=torch.bool)
    eps = torch.zeros(num_envs, bfm.config.latent)
    age = np.zeros(num_envs, dtype=np.int64)
    lengths, by_rule, by_fall = [], [], []
    for _ in range(steps):
        mean = student_mean(bfm, bfm_inputs(masker(td.clone(), start)), unmasked_future(td), eps, "prior")
        action = (mean + math.exp(log_std) * torch.randn(mean.shape, generator=generator)).clamp(-1, 1)
        out, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
        age += 1
        done = out["next", keys.DONE].reshape(-1).numpy()
        lengths.append(age[done])
        fell = out["next", keys.FALLEN].reshape(-1).numpy()[done]
        by_fall.append(fell)
        by_rule.append(out["next", keys.TERMINATED].reshape(-1).numpy()[done] & ~fell)
        age[done] = 0
        start = torch.from_numpy(done)
    running = age > 0  # counted at their length so far: the median is a lower bound where many run on
    lengths.append(age[running])
    by_rule.append(np.zeros(running.sum(), dtype=bool))
    by_fall.append(np.zeros(running.sum(), dtype=bool))
    dt = env.base_env.control_dt
    return (np.concatenate(lengths) * dt, np.concatenate(by_rule), np.concatenate(by_fall),
            task.resyncs.sum() / (num_envs * steps * dt))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bfm_flag(parser)
    parser.add_argument("--motion", default="tasktokens/data/motions_v2")
    parser.add_argument("--clips", nargs="+", default=None, help="default: every locomotion clip of --motion")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--walk-prompts", type=float, default=0.25)
    parser.add_argument("--jc-pattern", type=float, default=0.25)
    parser.add_argument("--rollout-log-std", type=float, default=ROLLOUT_LOG_STD,
                        help="the action noise's log-std (--rollout-log-std=-inf: the mean action)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    names = bfm_names(args)
    bfms = [load_bfm(bfm_path(name)) for name in names]
    clips = args.clips or [n for n in MotionLibrary(path=args.motion, mirror=False).names if is_locomotion(n)]
    motion = MotionLibrary(clips, path=args.motion)
    lines = ["| end rule | " + " | ".join(f"{name}: ended by the rule / a fall, median length" for name in names) + " |",
             "|---|" + "---|" * len(names)]
    for drift, leash, resync in RULES:
        cells = []
        for bfm in bfms:
            length, by_rule, by_fall, rate = episode_lengths(bfm, motion, drift, leash, resync, args.envs, args.steps,
                                                             args.walk_prompts, args.jc_pattern, args.rollout_log_std)
            cells.append(f"{100 * by_rule.mean():.0f} / {100 * by_fall.mean():.0f}% of {len(length)}, "
                         f"{np.median(length):.2f} s" + (f", {rate:.2f} resyncs/s" if resync else ""))
        label = f"drift {drift:g} m, leash {'off' if leash is None else f'{leash:g} m'}" + (", resync" if resync else "")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.results:
        hashes = ", ".join(bfm_label(name, bfm) for name, bfm in zip(names, bfms))
        details = (f"{args.envs} envs x {args.steps} steps of the tracking env on {motion.num_clips} clips (with mirrors) of "
                   f"{args.motion}, walk prompts {args.walk_prompts}, J.C. pattern {args.jc_pattern}, the prior latent, "
                   f"action noise exp({args.rollout_log_std}), seed 0; BFM {hashes}")
        flags = "".join(f" --bfm {name}" for name in names) + (" --clips " + " ".join(args.clips) if args.clips else "")
        write_results(args.results, "distill_episodes", "How long distillation's rollouts last, by end rule",
                      f"python benchmarks/distill_episodes.py{flags} --envs {args.envs} --steps {args.steps} "
                      f"--rollout-log-std={args.rollout_log_std} --results {args.results}", details, time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
