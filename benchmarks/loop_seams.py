"""How far the looping clips jump where one cycle meets the next.

The mocap cycles are stored with their last frame meant to be the next cycle's first, but they do
not close: the last frame differs from the first in joint angles and in the root's tilt. The
MotionLibrary repeats each cycle as it is, so the reference jumps at every seam. This reports, per
looping clip, the mismatch and the largest one-step body displacement across a seam next to the
largest inside a cycle.

    python benchmarks/loop_seams.py --results benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from tasktokens.bench import write_results
from tasktokens.envs import MotionLibrary
from tasktokens.envs.motion import default_motion_dir
from tasktokens.envs.rotations import quat_conj, quat_from_yaw, quat_mul, quat_to_rotvec, quat_yaw


def tilt_mismatch_deg(cycle: np.ndarray) -> float:
    """Angle between the first and last frames' root orientations with their headings removed."""
    q = torch.from_numpy(cycle[[0, -1], 3:7])
    tilt = quat_mul(quat_from_yaw(-quat_yaw(q)), q)
    return math.degrees(float(quat_to_rotvec(quat_mul(quat_conj(tilt[0]), tilt[1])).norm()))


def seam_rows(motion: MotionLibrary) -> list[str]:
    cycles = np.load(default_motion_dir() / "clips.npz")
    rows = []
    for clip, name in enumerate(motion.names):
        if not bool(motion.loops[clip]):
            continue
        cycle = cycles[name]
        period = len(cycle) - 1
        times = np.arange(int(motion.num_frames[clip])) / motion.fps
        pos = motion.body_frames(np.full(len(times), clip), times)["pos"]
        step = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=1) * 100  # cm, worst body
        at_seam = np.zeros(len(step), dtype=bool)
        at_seam[period - 1 :: period] = True
        joints = math.degrees(np.abs(cycle[0, 7:] - cycle[-1, 7:]).max())
        rows.append(f"| {name} | {joints:.0f} | {tilt_mismatch_deg(cycle):.1f} | "
                    f"{step[at_seam].max():.1f} | {step[~at_seam].max():.1f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    lines = ["| clip | joint mismatch, worst joint (deg) | root tilt mismatch (deg) | "
             "largest body step across a seam (cm) | largest inside a cycle (cm) |",
             "|---|---|---|---|---|", *seam_rows(MotionLibrary(mirror=False))]
    print("\n".join(lines))
    if args.results:
        details = ("last frame of each stored cycle against its first; body steps are one 30 Hz step of the "
                   "worst body over the unrolled 10 s clip")
        write_results(args.results, "loop_seams", "Loop seams of the looping clips",
                      f"python benchmarks/loop_seams.py --results {args.results}", details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
