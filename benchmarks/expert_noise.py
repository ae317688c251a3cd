"""Stage-1 experts under action noise: can they label the states that a noisy rollout visits?

    python benchmarks/expert_noise.py --expert pretraining/expert_v2/walk/checkpoint.pt \
        --results benchmarks/RESULTS.md

DAgger with noise in the rollouts (DART) teaches a student to recover only if its expert recovers:
the expert labels the noisy states, and an expert that falls under the noise labels falls. Each
expert tracks each of the clips (and mirrors) from its start for `--steps` steps with its mean
action plus Gaussian noise of each `--log-std` (none: the mean action), in one tracking episode per
clip (`training/evaluate.py`'s rule: whole clip tracked, within the drift bound); the noise is drawn
from a fixed seed. PPO samples Task Tokens' actions at exp(-2.9) in the paper's setting, exp(-4) in
this project's CPU default.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tasktokens.bench import write_results
from tasktokens.checkpoints import load_checkpoint, recorded_actuation
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.modules.expert import load_tracking_expert
from tasktokens.training import evaluate as ev
from tasktokens.training.controllability import motion_v2_dir

CLIPS = ["walk", "walk_x0.7", "walk_x1.3", "turn_left0", "walk_then_faster", "walk_then_arc4"]


LEGS = ("hip", "knee", "ankle")
# Which actuators the noise goes on (by name): all of them as PPO samples it, or one group alone, to
# see which joints the humanoid's balance cannot take noise on.
JOINT_GROUPS = {
    "all": lambda name: True,
    "legs": lambda name: any(k in name for k in LEGS),
    "hips": lambda name: "hip" in name,
    "knees": lambda name: "knee" in name,
    "ankles": lambda name: "ankle" in name,
    "upper": lambda name: not any(k in name for k in LEGS),
}


def noisy(policy: ev.Policy, log_std: float | None, seed: int, mask: torch.Tensor | None = None) -> ev.Policy:
    """`policy` with Gaussian noise of std exp(log_std) added to its action (None: unchanged), on
    the actuators where `mask` is 1 (None: all)."""
    if log_std is None:
        return policy
    generator, sigma = torch.Generator().manual_seed(seed), float(np.exp(log_std))

    def act(td):
        action = policy(td)
        noise = sigma * torch.randn(action.shape, generator=generator)
        return action + (noise if mask is None else noise * mask)

    return act


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--expert", action="append", required=True, help="a stage-1 checkpoint (repeatable)")
    parser.add_argument("--clips", nargs="+", default=CLIPS)
    parser.add_argument("--motion", default=None, help="motion set folder (default: motion set v2)")
    parser.add_argument("--log-std", type=float, nargs="+", default=[-4.0, -2.9], help="noise levels besides none")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise-on", nargs="+", default=["all"], choices=sorted(JOINT_GROUPS),
                        help="the actuator groups the noise goes on, one row each (default: all, as PPO samples it)")
    parser.add_argument("--resync", action="store_true",
                        help="a drifted episode goes on from the nearest library frame: count clips kept going (no "
                             "fall, a library pose always near) for the steps, not clips tracked whole")
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    motion = MotionLibrary(args.clips, path=args.motion or motion_v2_dir())
    levels = [None, *args.log_std]
    header = " | ".join("mean action" if s is None else f"sigma exp({s:g})" for s in levels)
    lines = [f"| expert | actuation | its sigma | noise on | {header} |", "|---|---|---|---|" + "---|" * len(levels)]
    for path in args.expert:
        record = load_checkpoint(path)
        actuation = recorded_actuation(record)
        env = make_env("tracking", 1, motion=motion, actuation=actuation)
        actuators = [env.base_env.model.actuator(i).name for i in range(env.base_env.model.nu)]
        expert = load_tracking_expert(record, env)
        own = float(next(v for k, v in expert.state_dict().items() if k.endswith("log_std")).mean())
        for group in args.noise_on:
            mask = torch.tensor([float(JOINT_GROUPS[group](name)) for name in actuators])
            cells = []
            for log_std in levels:
                rows = ev.evaluate_tracking(noisy(ev.expert_policy(expert), log_std, args.seed, mask), motion,
                                            args.steps, resync=args.resync, actuation=actuation)
                tracked = sum(r["success"] for r in rows)
                cells.append(f"{tracked}/{len(rows)} (median {int(np.median([r['steps'] for r in rows]))} steps)")
            lines.append(f"| `{path}` | {actuation} | exp({own:.2f}) | {group} ({int(mask.sum())}) | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    table = "\n".join(lines)
    if args.results:
        command = ("python benchmarks/expert_noise.py " + " ".join(f"--expert {p}" for p in args.expert)
                   + (f" --clips {' '.join(args.clips)}" if args.clips != CLIPS else "")
                   + (f" --noise-on {' '.join(args.noise_on)}" if args.noise_on != ["all"] else "")
                   + f" --log-std {' '.join(f'{x:g}' for x in args.log_std)}"
                   + f" --steps {args.steps}{' --resync' if args.resync else ''} --results {args.results}")
        rule = ("kept up = a drifted episode goes on from the nearest library frame and never ends, on a fall or "
                "on no frame within the drift bound" if args.resync else "tracked = whole clip within the drift bound")
        details = (f"clips {', '.join(args.clips)} and their mirrors, one tracking episode each from its start, "
                   f"{args.steps} steps (or the clip's length); {rule}; the steps each clip lasted; 1 torch thread")
        grouped = args.noise_on != ["all"]  # another question than the noise as PPO samples it: its own section
        section = ("expert_noise" + ("_groups" if grouped else "") + ("_resync" if args.resync else ""),
                   "Stage-1 experts under action noise" + (", one joint group at a time" if grouped else "")
                   + (", resynced" if args.resync else ""))
        write_results(args.results, *section, command, details, time.perf_counter() - start, table)
    print(table)


if __name__ == "__main__":
    main()
