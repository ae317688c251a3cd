"""How long the tracking task's reference action alone follows each clip, open loop.

Every clip starts on its first frame (reference-state init) and the env steps with the
reference action (`("task", "ref_action")`, zero residual) until a body drifts past the
task's termination distance or 300 steps pass. It is the starting point of the expert's residual
policy: the longer it lasts, the more of a clip PPO sees before the first termination. Rows
compare the plain pose target with the velocity feed-forward the task uses.

    python benchmarks/reference_tracking.py --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tasktokens.bench import write_results
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.tasks import TrackingTask
from tasktokens.envs.tasks.tracking import DRIFT, REF_ACTION

MAX_STEPS = 300


def steps_on_track(motion: MotionLibrary, velocity_feedforward: bool) -> np.ndarray:
    """Per clip, control steps before the first termination (MAX_STEPS if none)."""
    n = motion.num_clips
    task = TrackingTask(motion, velocity_feedforward=velocity_feedforward)
    env = make_env(task, n, seed=0, motion=motion, max_episode_steps=MAX_STEPS + 1)
    task.schedule = (np.arange(n), np.zeros(n))
    td = env.reset()
    alive, steps = np.ones(n, dtype=bool), np.zeros(n, dtype=np.int64)
    for _ in range(MAX_STEPS):
        td["action"] = td[REF_ACTION]
        td = env.step(td)["next"]
        alive &= ~td["done"].squeeze(-1).numpy()
        steps += alive
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    motion = MotionLibrary(mirror=False)
    rows = {"pose target q_ref": steps_on_track(motion, False),
            "q_ref + (kv/kp) qdot_ref (shipped)": steps_on_track(motion, True)}
    lines = ["| reference action | " + " | ".join(motion.names) + " |", "|---|" + "---|" * motion.num_clips]
    lines += [f"| {label} | " + " | ".join(str(s) for s in steps) + " |" for label, steps in rows.items()]
    print("\n".join(lines))
    if args.results:
        details = (f"control steps (30 Hz) from each clip's first frame until a body is more than {DRIFT} m "
                   f"from the reference, at most {MAX_STEPS}; no policy, the reference action alone")
        write_results(args.results, "reference_tracking", "Open-loop reference tracking (the expert's starting point)",
                      f"python benchmarks/reference_tracking.py --results {args.results}", details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
