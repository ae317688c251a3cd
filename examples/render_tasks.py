"""Render a short random-action rollout of every task, targets drawn as markers.

    MUJOCO_GL=egl python examples/render_tasks.py --out docs/images --steps 60

Writes <task>.png (the last frame) and, with imageio installed (pip install -e ".[video]"),
<task>.mp4 for each task.
"""

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from PIL import Image  # noqa: E402

from tasktokens.envs import make_env  # noqa: E402
from tasktokens.envs.render import render_rollout, write_video  # noqa: E402
from tasktokens.envs.tasks import TASKS  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images"), help="folder for <task>.png (and .mp4)")
    parser.add_argument("--steps", type=int, default=60, help="random-action control steps per task")
    parser.add_argument("--seed", type=int, default=1, help="seeds the env (start pose, goals)")
    parser.add_argument("--tasks", default=",".join(t for t in TASKS if t != "upright"), help="comma-separated task names")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for task in args.tasks.split(","):
        env = make_env(task, 1, seed=args.seed, eval=True, success_termination=False).base_env
        frames = render_rollout(env, args.steps)
        Image.fromarray(frames[-1]).save(args.out / f"{task}.png")
        try:
            write_video(frames, args.out / f"{task}.mp4", fps=30)
        except (ImportError, RuntimeError) as e:  # no ffmpeg plugin: the frame only
            print(f"{task}: no MP4 ({e})")
        print(f"{task}: {len(frames)} frames -> {args.out / task}.png")


if __name__ == "__main__":
    main()
