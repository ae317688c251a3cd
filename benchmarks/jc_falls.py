"""Where the frozen BFM falls under Direction's J.C. prompt: by the first goal's speed and turn.

J.C.-only (nothing trained) on Direction's evaluation env, N envs from walk and turn starts, the
first 199-step segment: the share of envs that fell, by the first goal's target speed and by the
turn it asks (target direction against the start heading). A BFM that follows its prompt falls
where the prompt leaves its data (fast, or turning hard) and, if it is unstable, where it does not;
this says which, beside the shipped BFM. The last rows ask instead what each start already does
(its root's speed and direction of travel, a stop below STILL_SPEED: the walk prompts distillation
shows), then that turned or sped up by a fixed amount: where a BFM that stands under its own
data's prompts starts to fall.

    python benchmarks/jc_falls.py --bfm shipped --bfm pretraining/distill_v6/student.pt --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tasktokens import keys
from tasktokens.bench import add_bfm_flag, bfm_label, bfm_names, bfm_path, write_results
from tasktokens.envs import make_env
from tasktokens.envs.observations import heading
from tasktokens.envs.tasks.common import wrap_angle
from tasktokens.envs.tasks.direction import SEGMENT_STEPS
from tasktokens.envs.tasks.tracking import STILL_SPEED
from tasktokens.modules.bfm import load_bfm
from tasktokens.training.task_tokens import load_eval_policy

SPEED_BANDS = ((0.0, 1e-6, "stop"), (1.2, 2.0, "1.2-2 m/s"), (2.0, 3.0, "2-3 m/s"), (3.0, 4.0, "3-4 m/s"),
               (4.0, 6.01, "4-6 m/s"))
TURN_BANDS = ((0.0, 0.8), (0.8, 1.6), (1.6, 2.4), (2.4, math.pi + 1e-6))  # rad
OWN_ASKS = ((0.0, 1.0), (0.5, 1.0), (1.0, 1.0), (2.0, 1.0), (0.0, 1.5), (0.0, 2.0), (0.0, 3.0),
            (1.0, 1.5), (2.0, 1.5), (2.0, 2.0))  # (turn rad, speed factor)


@torch.no_grad()
def first_segment_falls(bfm_path: str | None, num_envs: int, own_ask: tuple[float, float] | None = None,
                        seed: int = 0):
    """(first target speed (N,), first turn asked (N,) rad, fell in the first segment (N,) bool);
    `own_ask` (turn rad, speed factor): the first goal is each start's own travel turned and its
    speed scaled (from the second step on: the first step's prompt is the drawn goal's)."""
    policy = load_eval_policy(None, "direction", bfm_path)
    actor = policy.actor
    env = make_env("direction", num_envs, seed=seed, eval=True, priors="jc", actuation=policy.actuation)
    td = env.reset()
    task, bodies = env.base_env.task, env.base_env.sim.body_arrays()
    if own_ask is not None:
        velocity = bodies.lin_vel[:, 0, :2]
        speed = np.linalg.norm(velocity, axis=-1)
        task.set_goal(np.arange(num_envs), wrap_angle(np.arctan2(velocity[:, 1], velocity[:, 0]) + own_ask[0]),
                      np.where(speed < STILL_SPEED, 0.0, speed * own_ask[1]))
    speed = task.speed.copy()
    turn = np.abs(wrap_angle(task.angle - heading(bodies.rot)))
    fell = np.zeros(num_envs, dtype=bool)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(SEGMENT_STEPS):
            data, td = env.step_and_maybe_reset(actor(td))
            fell |= data["next", keys.FALLEN].reshape(-1).numpy()
    return speed, turn, fell


def share(fell: np.ndarray, rows: np.ndarray) -> str:
    return f"{100 * fell[rows].mean():.0f}% of {rows.sum()}" if rows.any() else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bfm_flag(parser)
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    names = bfm_names(args)
    runs = [first_segment_falls(bfm_path(name), args.envs) for name in names]
    own = {ask: [first_segment_falls(bfm_path(name), args.envs, own_ask=ask) for name in names]
           for ask in OWN_ASKS}
    lines = ["| first goal | " + " | ".join(f"{name}: fell" for name in names) + " |", "|---|" + "---|" * len(names)]
    for low, high, label in SPEED_BANDS:
        lines.append(f"| speed {label} | " + " | ".join(share(f, (s >= low) & (s < high)) for s, _, f in runs) + " |")
    for low, high in TURN_BANDS:
        lines.append(f"| turn {low:.1f}-{min(high, math.pi):.1f} rad, speed < 3 m/s | "
                     + " | ".join(share(f, (t >= low) & (t < high) & (s < 3.0)) for s, t, f in runs) + " |")
    lines.append("| all | " + " | ".join(share(f, np.ones_like(f)) for *_, f in runs) + " |")
    for (turn, factor), ask_runs in own.items():
        ask = ("its own speed and direction" if (turn, factor) == (0.0, 1.0) else
               f"its own speed, turned {turn:g} rad" if factor == 1.0 else
               f"its own direction, x{factor:g} its speed" if turn == 0.0 else
               f"turned {turn:g} rad at x{factor:g} its speed")
        lines.append(f"| all, asked {ask} | " + " | ".join(share(f, np.ones_like(f)) for *_, f in ask_runs) + " |")
    print("\n".join(lines))
    if args.results:
        hashes = ", ".join(bfm_label(name, load_bfm(bfm_path(name))) for name in names)
        details = (f"J.C.-only on Direction's evaluation env, {args.envs} envs, seed 0, the first {SEGMENT_STEPS}-step "
                   f"segment, the mean action; BFM {hashes}")
        flags = "".join(f" --bfm {name}" for name in names)
        write_results(args.results, "jc_falls", "Where J.C.-only falls on Direction: the first goal's speed and turn",
                      f"python benchmarks/jc_falls.py{flags} --envs {args.envs} --results {args.results}", details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
