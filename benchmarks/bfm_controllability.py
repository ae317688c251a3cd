"""Does a BFM follow its prompt? Every figure of the controllable-BFM must-show list, for one or
more BFMs side by side in one run (tasktokens.training.controllability has the measurements).

Rows, each with its target: the speed made when asked 0.75-3 m/s straight ahead (median over
the envs that never fell of their mean speed along the target over steps 60-198; met when within
+-20% of the ask with 90% of the envs never fallen); stop (asked
0 m/s: envs below 0.3 m/s mean planar speed over steps 60-89, never fallen); turn (asked a 90 deg
change of direction at 1 m/s, half left and half right: envs whose heading is within 20 deg of it
at step 90, never fallen); noise (Direction's training env, `jc_survival`'s setting: walkers up
after 200 steps at the mean action, at sigma exp(-2.9) and, without a target, at exp(-4): the sigma
`tasktokens train` samples Task Tokens with on CPU); prompt authority (RMS action
difference at the same walking states); the latent (KL(posterior || prior) at the end of
distillation where the checkpoint records it, the same KL measured on v2 tracking states, and the
RMS action change of z drawn at the prior's sigma); tracking on motion set v2 (full body and
sparse, `tasktokens eval-tracking`'s rule).

    python benchmarks/bfm_controllability.py --bfm shipped --bfm runs/distill_v2/student.pt --results benchmarks/RESULTS.md
    python benchmarks/bfm_controllability.py --quick     # under 3 minutes: fewer envs, shorter tracking
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tasktokens.bench import add_bfm_flag, bfm_label, bfm_names, bfm_path, write_results
from tasktokens.cli import POSITIVE
from tasktokens.envs.motion import MotionLibrary
from tasktokens.modules.bfm import load_bfm
from tasktokens.training import controllability as ctl
from tasktokens.training import evaluate as ev
from tasktokens.training.task_tokens import TaskTokensConfig

SPEEDS = (0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
SPEED_TOLERANCE = 0.2
UP_SHARE = 0.9  # a speed counts as made when this share of the envs never fell
STOP_SPEED, STOP_STEPS = 0.3, slice(60, 90)
TURN, TURN_TOLERANCE, TURN_STEP = np.pi / 2, np.radians(20), 89
PPO_SIGMA = float(np.exp(-2.9))
TASK_TOKENS_CPU_LOG_STD = TaskTokensConfig().bfm_log_std  # the sigma `tasktokens train` samples Task Tokens with


def speed_cell(rollout: ctl.Rollout, asked: float) -> tuple[str, bool]:
    up = ~rollout.fell
    if not up.any():
        return f"all {len(up)} fell", False
    made = rollout.along[60:].mean(0)[up]
    q1, median, q3 = np.percentile(made, (25, 50, 75))
    met = abs(median - asked) <= SPEED_TOLERANCE * asked and up.mean() >= UP_SHARE
    return f"{median:.2f} ({q1:.2f}-{q3:.2f}), {up.sum()}/{len(up)} up", met


def rows_for(bfm, args, motion: MotionLibrary) -> list[tuple[str, str, str, bool | None]]:
    """(figure, target, value, met) for one BFM."""
    n, rows = args.envs, []
    for starts in args.starts:
        for asked in SPEEDS:
            value, met = speed_cell(ctl.asked_rollout(bfm, asked, num_envs=n, starts=starts, seed=args.seed), asked)
            rows.append((f"speed asked {asked:g} m/s ({starts} starts)", f"+-{SPEED_TOLERANCE:.0%}", value, met))
        stop = ctl.asked_rollout(bfm, 0.0, num_envs=n, steps=STOP_STEPS.stop, starts=starts, seed=args.seed)
        share = float(((stop.planar[STOP_STEPS].mean(0) < STOP_SPEED) & ~stop.fell).mean())
        rows.append((f"stop: below {STOP_SPEED} m/s after 2 s, no fall ({starts} starts)", ">= 90%", f"{share:.0%}", share >= 0.9))
        sides = np.where(np.arange(n) % 2 == 0, TURN, -TURN)
        turn = ctl.asked_rollout(bfm, 1.0, sides, num_envs=n, steps=TURN_STEP + 1, starts=starts, seed=args.seed)
        share = float(((turn.heading_error[TURN_STEP] < TURN_TOLERANCE) & ~turn.fell).mean())
        rows.append((f"turn 90 deg at 1 m/s: within 20 deg after 3 s, no fall ({starts} starts)", ">= 90%",
                     f"{share:.0%}", share >= 0.9))
    for log_std, need in ((None, 90), (-2.9, 85), (TASK_TOKENS_CPU_LOG_STD, None)):  # the last: no target
        up, _ = ctl.survival(bfm, args.survival_envs, 200, log_std, seed=args.seed)
        label = "mean action" if log_std is None else f"sigma exp({log_std:g})"
        if need is None:
            rows.append((f"walkers up after 200 steps, {label} (Task Tokens' CPU default)", "-",
                         f"{up}/{args.survival_envs}", None))
            continue
        need = int(np.ceil(need / 96 * args.survival_envs))
        rows.append((f"walkers up after 200 steps, {label}", f">= {need}/{args.survival_envs}",
                     f"{up}/{args.survival_envs}", up >= need))
    env, td = ctl.walking_states(bfm, n, seed=args.seed)
    for name, a, b, target in (("turn left 90 vs right 90", (1.0, TURN), (1.0, -TURN), 3 * PPO_SIGMA),
                               ("ahead vs stop", (1.0, 0.0), (0.0, 0.0), None),
                               ("ahead 1 vs 4 m/s", (1.0, 0.0), (4.0, 0.0), None)):
        value = ctl.prompt_authority(bfm, env, td, a, b)
        rows.append((f"authority: RMS action difference, {name}", f">= {target:.3f}" if target else "-",
                     f"{value:.3f}", value >= target if target else None))
    end_kl = bfm.metrics.get("kl")
    rows.append(("KL(posterior || prior) at the end of distillation (nats)", ">= 1",
                 "-" if end_kl is None else f"{end_kl:.4f}", None if end_kl is None else end_kl >= 1))
    kl = ctl.latent_kl(bfm, motion, n, seed=args.seed)
    rows.append(("KL(posterior || prior) on v2 tracking states (nats)", "-", f"{kl:.3f}", None))
    gain = ctl.latent_gain(bfm, td, seed=args.seed)
    rows.append(("z at the prior's sigma: RMS action change", ">= 0.02", f"{gain:.4f}", gain >= 0.02))
    for conditioning, targets in (("full", (0.6, 0.9)), ("sparse", (None, 0.7))):
        summary = ev.summary(ev.evaluate_tracking(ev.bfm_policy(bfm, conditioning), motion, args.tracking_steps,
                                                  actuation=bfm.actuation))
        if targets[0] is not None:
            rows.append((f"tracking {conditioning}: all v2 clips", f">= {targets[0]:.0%}", f"{summary['success']:.1%}",
                         summary["success"] >= targets[0]))
        rows.append((f"tracking {conditioning}: v2 locomotion clips", f">= {targets[1]:.0%}",
                     f"{summary['locomotion_success']:.1%}", summary["locomotion_success"] >= targets[1]))
        error = summary["mean_error_cm_where_success"]
        rows.append((f"tracking {conditioning}: error where tracked", "<= 10 cm", f"{error:.1f} cm", error <= 10))
    return rows


def table(names: list[str], per_bfm: list[list[tuple]]) -> str:
    mark = {True: " (met)", False: " (not met)", None: ""}
    lines = ["| figure | target | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for i, (figure, target, *_) in enumerate(per_bfm[0]):
        cells = [f"{rows[i][2]}{mark[rows[i][3]]}" for rows in per_bfm]
        lines.append(f"| {figure} | {target} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bfm_flag(parser)
    parser.add_argument("--quick", action="store_true", help="32 envs, stand starts only, 90 tracking steps")
    parser.add_argument("--envs", type=POSITIVE, default=None, help="envs per rollout (default 64; --quick 32)")
    parser.add_argument("--survival-envs", type=POSITIVE, default=None, help="envs of the noise rows (default 96; --quick 32)")
    parser.add_argument("--tracking-steps", type=POSITIVE, default=None, help="steps per clip (default 300; --quick 90)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    args.envs = args.envs or (32 if args.quick else 64)
    args.survival_envs = args.survival_envs or (32 if args.quick else 96)
    args.starts = ("stand",) if args.quick else ctl.STARTS
    args.tracking_steps = args.tracking_steps or (90 if args.quick else ev.MAX_STEPS)
    start = time.perf_counter()
    names = bfm_names(args)
    motion = MotionLibrary(path=ctl.motion_v2_dir())
    per_bfm, labels = [], []
    for name in names:
        bfm = load_bfm(bfm_path(name))
        per_bfm.append(rows_for(bfm, args, motion))
        labels.append(bfm_label(name, bfm))
        print(f"{labels[-1]} done after {time.perf_counter() - start:.0f} s", flush=True)
    text = table(labels, per_bfm)
    print(text)
    if args.results:
        flags = "".join(f" --bfm {name}" for name in names) + (" --quick" if args.quick else "")
        details = (f"{args.envs} envs per rollout, seed {args.seed}, starts: {', '.join(args.starts)} (stand: motion "
                   f"set v2's idle pose; walk: the core set's straight walks); noise rows on {args.survival_envs} envs "
                   f"of Direction's training env; tracking on motion set v2, {args.tracking_steps} steps per clip")
        write_results(args.results, "bfm_controllability" + ("_quick" if args.quick else ""),
                      "Controllability of the BFM: speed, stop, turn, noise, authority, latent, tracking",
                      f"python benchmarks/bfm_controllability.py{flags} --results {args.results}", details,
                      time.perf_counter() - start, text)


if __name__ == "__main__":
    main()
