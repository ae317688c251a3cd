"""BFM forward and forward+backward samples/s at batch 256, CPU default and paper configs.

    python benchmarks/bfm_throughput.py --batch 256 --seconds 3 --results benchmarks/RESULTS.md

Forward is inference as a frozen BFM runs it in a rollout (no grad); forward+backward is a
training step's cost (MSE on the action mean, gradients for every parameter).
"""

from __future__ import annotations

import argparse
import time

import torch

from tasktokens.bench import write_results
from tasktokens.envs.priors import ENTRIES, NUM_TARGETS, TARGET_FEATURES, TEXT_FEATURES
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel


def inputs(batch: int) -> dict:
    return dict(
        observation=torch.randn(batch, 223), targets=torch.randn(batch, NUM_TARGETS, TARGET_FEATURES),
        target_slots=torch.rand(batch, NUM_TARGETS, 2 * ENTRIES) < 0.5, target_mask=torch.rand(batch, NUM_TARGETS) < 0.5,
        text=torch.randn(batch, TEXT_FEATURES), text_mask=torch.rand(batch, 1) < 0.5,
    )


def rate(step, batch: int, seconds: float) -> float:
    step()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        count += batch
    return count / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--results", default=None)
    args = parser.parse_args()
    start = time.perf_counter()
    lines = ["| config | parameters | forward samples/s | forward+backward samples/s |", "|---|---|---|---|"]
    for name, config in (("CPU default (d 128, 3 layers)", BFMConfig()), ("paper (d 512, 4 layers)", BFMConfig.paper())):
        model = BehaviorFoundationModel(config)
        x = inputs(args.batch)
        model.eval()

        def forward():
            with torch.no_grad():
                model(**x)

        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
        target = torch.randn(args.batch, config.action_size)

        def train_step():
            optimizer.zero_grad()
            torch.nn.functional.mse_loss(model(**x), target).backward()
            optimizer.step()

        params = sum(p.numel() for p in model.parameters())
        lines.append(f"| {name} | {params / 1e6:.2f} M | {rate(forward, args.batch, args.seconds):,.0f} | "
                     f"{rate(train_step, args.batch, args.seconds):,.0f} |")
        print(lines[-1], flush=True)
    if args.results:
        command = f"python benchmarks/bfm_throughput.py --batch {args.batch} --seconds {args.seconds} --results {args.results}"
        details = f"batch {args.batch}, {torch.get_num_threads()} torch threads, random inputs"
        write_results(args.results, "bfm_throughput", "BFM throughput", command, details,
                      time.perf_counter() - start, "\n".join(lines))


if __name__ == "__main__":
    main()
