"""Validation of the naturalness score (training/naturalness.py) before it is used: the mean
distance of a policy's motion to the nearest motion of the clips, for policies whose answer is
known. Clip playback through the simulator must score best, random actions and a humanoid that
holds its mid-range pose (and falls) worst, and the score must separate the walking BFM from
PPO's own gait.

Rows, each on Direction's evaluation env from walk and turn frames (no fall termination), N envs
x S steps: the clips played back through the simulator (each step the next reference frame is set
and observed), the stage-1 expert tracking the walks, the frozen BFM on Direction's J.C. prior,
PPO from scratch on Direction (reference_runs/direction/ppo), random actions, and the zero action.

    python benchmarks/naturalness.py --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from tasktokens import keys
from tasktokens.bench import write_results
from tasktokens.cli import POSITIVE
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.tasks.common import WALK_STARTS
from tasktokens.envs.observations import heading, state_observation
from tasktokens.modules.expert import load_tracking_expert
from tasktokens.modules.frozen import bfm_hashes
from tasktokens.names import DEFAULT_ACTUATION
from tasktokens.training.naturalness import NaturalnessReference
from tasktokens.training.task_eval import evaluate_task
from tasktokens.training.task_tokens import load_eval_policy, make_eval_env

PPO = "reference_runs/direction/ppo/checkpoint.pt"


def playback(reference: NaturalnessReference, num_envs: int, steps: int) -> tuple[float, float]:
    """The walk and turn clips set into the simulator frame by frame and observed by the env."""
    motion = MotionLibrary(list(WALK_STARTS))
    env = make_env("tracking", num_envs, seed=0, motion=motion, max_episode_steps=steps + 1).base_env
    env.reset()
    clips = torch.arange(num_envs) % motion.num_clips
    observed = []
    for step in range(steps):
        qpos, qvel, _ = motion.pose(clips, torch.full((num_envs,), step / motion.fps, dtype=torch.double))
        env.set_state(np.arange(num_envs), qpos, qvel)
        bodies = env.sim.body_arrays()
        observed.append(state_observation(bodies, heading(bodies.rot)))
    trajectory = torch.stack(observed)
    return reference.score([trajectory[:, i] for i in range(num_envs)]), 0.0


def tracking_expert(reference: NaturalnessReference, num_envs: int, steps: int) -> tuple[float, float]:
    motion = MotionLibrary(list(WALK_STARTS))
    env = make_env("tracking", num_envs, seed=0, eval=True, motion=motion, max_episode_steps=steps)
    result = evaluate_task(load_tracking_expert("pretraining/expert/checkpoint.pt", env), env, naturalness=reference)
    return result["naturalness"], result["fall_rate"]


def on_direction(reference: NaturalnessReference, policy, num_envs: int, steps: int, priors: str,
                 actuation: str = DEFAULT_ACTUATION) -> tuple[float, float]:
    """On the actuation the policy was trained on (the BFM's, for the J.C.-only row)."""
    env = make_eval_env("direction", "jc_only" if priors == "jc" else "ppo", priors, num_envs, 0, steps,
                        actuation=actuation)
    result = evaluate_task(policy, env, naturalness=reference)
    return result["naturalness"], result["fall_rate"]


def constant_or_random(kind: str):
    def act(td):
        shape = td[keys.OBSERVATION].shape[:-1] + (28,)
        return td.set(keys.ACTION, torch.rand(shape) * 2 - 1 if kind == "random" else torch.zeros(shape))
    return act


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=POSITIVE, default=32)
    parser.add_argument("--steps", type=POSITIVE, default=300)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    reference = NaturalnessReference()
    bfm, ppo = load_eval_policy(None, "direction"), load_eval_policy(PPO)
    bfm_hash = bfm_hashes(bfm.actor)[0][:8]
    rows = [
        ("clip playback through the simulator (walks, turns)", playback(reference, args.envs, args.steps)),
        ("stage-1 expert tracking the walks and turns", tracking_expert(reference, args.envs, args.steps)),
        (f"frozen BFM ({bfm_hash}, {bfm.actuation}), J.C. only on Direction",
         on_direction(reference, bfm.actor, args.envs, args.steps, "jc", bfm.actuation)),
        ("PPO from scratch on Direction (5M frames)",
         on_direction(reference, ppo.actor, args.envs, args.steps, "none", ppo.actuation)),
        ("random actions", on_direction(reference, constant_or_random("random"), args.envs, args.steps, "none")),
        ("zero action (mid-range pose held: falls)", on_direction(reference, constant_or_random("zero"), args.envs,
                                                                  args.steps, "none")),
    ]
    lines = ["| motion | naturalness (0: the clips' own; lower is closer) | fall rate |", "|---|---|---|"]
    lines += [f"| {name} | {score:.3f} | {fall:.0%} |" for name, (score, fall) in rows]
    table = "\n".join(lines)
    print(table)
    if args.results:
        details = (f"{args.envs} envs x {args.steps} steps each, seed 0; windows of 4 steps of the 223-d state, "
                   "standardised by the core clips' statistics, RMS distance to the nearest clip window")
        write_results(args.results, "naturalness", "Naturalness score: validation",
                      f"python benchmarks/naturalness.py --results {args.results}", details,
                      time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
