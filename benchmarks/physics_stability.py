"""How often the humanoid's physics blows up under random and bang-bang actions.

Counts MuJoCo instabilities (its own warning + reset, which BatchedSim reports) over N envs x T
control steps. Only blown-up envs are put back on their feet, fallen ones are not, so they keep
thrashing on the floor: a harsher test than any policy's rollout. Rows vary the armature factor (armature = factor * kp * dt^2),
columns the actuation (assets/humanoid.py: its gains set kp, its action scale how far a +-1 action reaches).

    python benchmarks/physics_stability.py --envs 64 --steps 600 --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from tasktokens.assets.humanoid import ACTUATIONS, ARMATURE_FACTOR, FRAME_SKIP, action_offset_scale, humanoid_xml
from tasktokens.bench import write_results
from tasktokens.envs.sim import BatchedSim


def blowups(armature_factor: float, actions: str, envs: int, steps: int, actuation: str, seed: int = 0) -> int:
    model = mujoco.MjModel.from_xml_string(humanoid_xml(armature_factor, actuation))
    sim = BatchedSim(model, envs)
    sim.set_state(np.arange(envs), np.tile(model.qpos0, (envs, 1)), np.zeros((envs, model.nv)))
    offset, scale = (np.asarray(v) for v in action_offset_scale(model, actuation))
    rng = np.random.default_rng(seed)
    count = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (envs, model.nu))
        sim.ctrl[:] = offset + scale * (np.sign(a) if actions == "bang-bang" else a)
        failed = sim.step(FRAME_SKIP)
        count += failed.size
        if failed.size:
            sim.set_state(failed, np.tile(model.qpos0, (failed.size, 1)), np.zeros((failed.size, model.nv)))
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--factors", default="1,2,4")
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    kinds = ("uniform", "bang-bang")
    header = " | ".join(f"{a}: {'uniform random' if k == 'uniform' else 'bang-bang (+-1)'}" for a in ACTUATIONS for k in kinds)
    lines = [f"| armature factor | {header} |", "|---|" + "---|" * (len(ACTUATIONS) * len(kinds))]
    for factor in (float(f) for f in args.factors.split(",")):
        counts = [blowups(factor, kind, args.envs, args.steps, actuation) for actuation in ACTUATIONS for kind in kinds]
        shipped = " (shipped)" if factor == ARMATURE_FACTOR else ""
        lines.append(f"| {factor:g}{shipped} | " + " | ".join(str(c) for c in counts) + " |")
        print(lines[-1], flush=True)
    if args.results:
        command = (f"python benchmarks/physics_stability.py --envs {args.envs} --steps {args.steps} "
                   f"--factors {args.factors} --results {args.results}")
        details = (f"{args.envs} envs x {args.steps} control steps (4 substeps each) per cell, fallen humanoids "
                   "are not reset and keep thrashing")
        write_results(args.results, "physics_stability",
                      "Physics stability (blow-ups MuJoCo detected and the env recovered from)", command, details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
