"""What Direction's success rule asks of a gait, and where each policy meets it, by target speed.

Direction's segment succeeds when, after the grace period, the root's speed along the target
direction stays within +-20% of the target at every 30 Hz step (SPEC section 4). Two tables:

1. The straight gaits of the MotionLibrary, measured the way the task measures the humanoid (the
   root's displacement over one control step): a gait whose fastest step is more than 1.2/0.8 =
   1.5 times its slowest fails every target speed, even replayed perfectly; and the targets start
   at 1.2 m/s.
2. The evaluation's windows (`evaluate_task`, 300-step episodes) split by the target speed they
   were measured on, for each policy: the reference runs' Task Tokens and PPO-from-scratch
   checkpoints and the J.C.-only baseline by default.
3. The frozen BFM's speed response: J.C.-only asked to walk straight ahead (the target direction
   set to each env's heading at the start) at one speed for all envs, and the speed it makes
   along it, from the grace period to the segment's end, in the envs that never fell.

    python benchmarks/direction_envelope.py --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tasktokens.bench import write_results
from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.tasks.direction import GRACE_STEPS, SEGMENT_STEPS, SPEED_RANGE, SPEED_TOLERANCE
from tasktokens.modules.bfm import load_bfm
from tasktokens.training.controllability import asked_rollout
from tasktokens.training.task_eval import evaluate_task
from tasktokens.training.task_tokens import load_eval_policy

STRAIGHT_GAITS = ("walk", "walk_forward", "run")
SPEED_BINS = ((0.0, 0.0), (SPEED_RANGE[0], 2.0), (2.0, 3.0), (3.0, SPEED_RANGE[1]))  # m/s; (0, 0): stop
REFERENCE = "reference_runs/direction"
ASKED_SPEEDS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)  # m/s


def step_speeds(motion: MotionLibrary, clip: str) -> np.ndarray:
    """The clip's root speed at each 30 Hz step, along its mean direction of travel."""
    i = motion.clip_index(clip)
    times = torch.arange(int(motion.num_frames[i]), dtype=torch.double) / motion.fps
    qpos = motion.pose(torch.full_like(times, i, dtype=torch.long), times)[0].numpy()
    velocity = np.diff(qpos[:, :2], axis=0) * motion.fps
    travel = velocity.mean(0) / np.linalg.norm(velocity.mean(0))
    return velocity @ travel


def gait_rows(motion: MotionLibrary) -> list[str]:
    rows = ["| clip | mean speed | slowest / fastest step | fastest / slowest | target speeds it passes at every step |",
            "|---|---|---|---|---|"]
    for clip in STRAIGHT_GAITS:
        u = step_speeds(motion, clip)
        low, high = u.max() / (1 + SPEED_TOLERANCE), u.min() / (1 - SPEED_TOLERANCE)
        passes = f"{low:.2f}-{high:.2f} m/s" if low <= high else "none"
        rows.append(f"| {clip} | {u.mean():.2f} m/s | {u.min():.2f} / {u.max():.2f} m/s | "
                    f"{u.max() / u.min():.2f} | {passes} |")
    return rows


def speed_bin_rates(result: dict) -> list[str]:
    """'rate (windows)' per SPEED_BINS bin and overall, from evaluate_task(..., per_window=True)."""
    speed, success = result["window_goals"][:, 2], result["window_success"].float()
    cells = []
    for low, high in SPEED_BINS:
        inside = speed == 0 if high == 0 else (speed >= low) & (speed <= high if high == SPEED_RANGE[1] else speed < high)
        cells.append(f"{success[inside].mean().item():.1%} ({int(inside.sum())})" if inside.any() else "-")
    return cells + [f"{result['success_rate']:.1%} ({int(result['windows'])})"]


def speed_response(bfm: str | None, num_envs: int, seed: int) -> list[str]:
    """Table 3: per asked speed, the median and quartiles over the envs that never fell of their
    mean speed along the target from GRACE_STEPS to SEGMENT_STEPS, and how many never fell
    (training/controllability.asked_rollout from Direction's own starts)."""
    model = load_bfm(bfm)
    rows = ["| asked | speed made (median, quartiles) | envs that never fell |", "|---|---|---|"]
    for asked in ASKED_SPEEDS:
        rollout = asked_rollout(model, asked, num_envs=num_envs, steps=SEGMENT_STEPS - 1, starts="task", seed=seed)
        up = ~rollout.fell
        made = rollout.along[GRACE_STEPS:].mean(0)[up]
        q1, median, q3 = np.percentile(made, (25, 50, 75)) if up.any() else (np.nan,) * 3
        rows.append(f"| {asked:g} m/s | {median:.2f} m/s ({q1:.2f}-{q3:.2f}) | {up.sum()}/{num_envs} |")
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", nargs="*", default=[f"{REFERENCE}/task_tokens/checkpoint.pt",
                                                           f"{REFERENCE}/ppo/checkpoint.pt"])
    parser.add_argument("--no-jc", action="store_true", help="leave out the J.C.-only baseline")
    parser.add_argument("--bfm", default=f"{REFERENCE}/bfm.pt")
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--response-envs", type=int, default=64, help="envs per asked speed in table 3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    gaits = gait_rows(MotionLibrary())
    print("\n".join(gaits), flush=True)
    bins = [("stop" if high == 0 else f"{low:g}-{high:g} m/s") for low, high in SPEED_BINS]
    policies = ["| policy | " + " | ".join(bins) + " | all |", "|---|" + "---|" * (len(bins) + 1)]
    sources = [(c, None) for c in args.checkpoint] + ([] if args.no_jc else [(None, "direction")])
    for checkpoint, jc in sources:
        policy = load_eval_policy(checkpoint, jc, args.bfm)
        if policy.task != "direction":
            raise SystemExit(f"{checkpoint} is a {policy.task} checkpoint; this benchmark reads Direction's windows")
        result = evaluate_task(policy.actor, policy.eval_env(args.envs, args.seed), per_window=True)
        policies.append(f"| {policy.method} | " + " | ".join(speed_bin_rates(result)) + " |")
        print(policies[-1], flush=True)
    response = speed_response(args.bfm, args.response_envs, args.seed)
    table = ("\n".join(gaits) + "\n\nSuccess (windows) by the window's target speed:\n\n" + "\n".join(policies)
             + "\n\nJ.C.-only asked to walk straight ahead at one speed:\n\n" + "\n".join(response))
    print(table)
    if args.results:
        details = (f"gaits: the clips' root displacement per 30 Hz step along their mean direction; success "
                   f"+-{SPEED_TOLERANCE:.0%} at every step after the grace period. Policies: {args.envs} eval envs "
                   f"x one 300-step episode, seed {args.seed}, BFM {args.bfm}; checkpoints {', '.join(args.checkpoint)}. "
                   f"Speed response: {args.response_envs} eval envs per speed, the root's displacement per step "
                   f"along the target over steps {GRACE_STEPS}-{SEGMENT_STEPS - 1}")
        write_results(args.results, "direction_envelope",
                      "Direction: what the success rule asks of a gait, and success by target speed",
                      f"python benchmarks/direction_envelope.py --results {args.results}", details,
                      time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
