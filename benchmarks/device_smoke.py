"""One short Task Tokens training with the paper-size BFM on a CUDA GPU, physics on the CPU cores:
frames/s end to end, beside the same run with the networks on the CPU. Skipped (exit 0, one line)
where torch sees no CUDA device.

    python benchmarks/device_smoke.py --frames 65536 --envs 256 --results benchmarks/RESULTS.md

On a lent accelerator machine without mujoco / torchrl / tensordict and without a network, carry
the wheels from here and install them on that machine's own torch first (`--wheels DIR` does it
with `pip install --no-deps`, before anything imports them):

    pip download --only-binary :all: --no-deps --python-version 3.12 --platform manylinux_2_28_x86_64 \\
        -d wheels mujoco==4.0.1 mujoco-core mujoco-studio glfw pyopengl torchrl==0.14.1 tensordict==0.14.3 \\
        hoptorch pyvers cloudpickle orjson importlib_metadata zipp
    python benchmarks/device_smoke.py --wheels wheels --frames 65536 --envs 256

The BFM is untrained (BFMConfig.paper(), frozen): the figure is the cost of the paper's network,
not a result. The envs step on all CPU cores (MuJoCo threads follow torch's thread count).
"""

from __future__ import annotations

import argparse
import glob
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _install(wheels: str) -> None:
    files = sorted(glob.glob(str(Path(wheels) / "*.whl")))
    if not files:
        raise SystemExit(f"--wheels {wheels}: no .whl files there")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", *files], check=True)


def _rate(device: str, frames: int, envs: int, bfm_path: Path) -> float:
    from dataclasses import replace

    from tasktokens.training.task_tokens import TaskTokensConfig, train_task

    config = TaskTokensConfig()
    config = replace(config, num_envs=envs, eval_envs=envs, eval_steps=64,
                     ppo=replace(config.ppo, total_frames=frames, frames_per_batch=envs * 32, eval_every_frames=10 * frames))
    with tempfile.TemporaryDirectory() as run:
        out = train_task("direction", "task_tokens", run, config, bfm_path=bfm_path, device=device, progress=False)
    return out["frames"] / out["seconds"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=65536)
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--wheels", default=None, help="install these wheels (--no-deps) first")
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    if args.wheels:
        _install(args.wheels)
    import torch

    if not torch.cuda.is_available():
        print(f"no CUDA device (torch {torch.__version__}): skipped")
        return
    from tasktokens.bench import write_results
    from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, save_bfm

    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        bfm_path = Path(tmp) / "paper_bfm.pt"
        torch.manual_seed(0)
        save_bfm(BehaviorFoundationModel(BFMConfig.paper()).freeze(), bfm_path)
        rates = {device: _rate(device, args.frames, args.envs, bfm_path) for device in ("cuda", "cpu")}
    name = torch.cuda.get_device_name()
    table = "\n".join(["| networks and update on | frames/s |", "|---|---|",
                       *(f"| {device} | {rate:,.0f} |" for device, rate in rates.items())])
    print(table)
    if args.results:
        write_results(args.results, "device_smoke", f"Task Tokens with the paper-size BFM on {name}",
                      f"python benchmarks/device_smoke.py --frames {args.frames} --envs {args.envs} --results {args.results}",
                      f"{name}; Direction, {args.envs} envs x 32 steps, 4 epochs of 512; an untrained BFMConfig.paper(); "
                      f"{args.frames} frames per run", time.perf_counter() - start, table)


if __name__ == "__main__":
    main()
