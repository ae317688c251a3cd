"""Figures from training runs: success and return against frames, one line per run.

Reads the torchrl CSVLogger files a run writes (<run>/ppo/scalars/<name>.csv, "step,value" rows),
so a plot can be redrawn at any time, also of a run still going.
"""

from __future__ import annotations

import csv
from pathlib import Path

CURVES = (("eval_success_rate", "eval success rate (300-step episodes)"),
          ("episode_reward", "training episode return"))


def read_scalar(run_dir: str | Path, name: str) -> tuple[list[float], list[float]]:
    """(frames, values) of one logged scalar of a run; empty lists when it was never logged.

    The logger appends, so a run resumed from a checkpoint older than its last rows (or restarted)
    logs frame counts again: a row supersedes the earlier rows at the same or later frames."""
    path = Path(run_dir) / "ppo" / "scalars" / f"{name}.csv"
    if not path.exists():
        return [], []
    rows: list[tuple[float, float]] = []
    with open(path) as f:
        for step, value in (r for r in csv.reader(f) if r and r[0]):
            while rows and rows[-1][0] >= float(step):
                rows.pop()
            rows.append((float(step), float(value)))
    return [r[0] for r in rows], [r[1] for r in rows]


SMOOTH = 50  # rows of the per-batch training curves in a moving average


def moving_average(values: list[float], window: int) -> list[float]:
    """Mean of each value and up to window - 1 before it (as long as the input)."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v - (values[i - window] if i >= window else 0.0)
        out.append(total / min(i + 1, window))
    return out


def plot_runs(runs: dict[str, str | Path], out: str | Path, title: str = "",
              baselines: dict[str, float] | None = None) -> Path:
    """One panel per curve (success, return), one line per run (label -> run directory), the
    per-batch return smoothed over SMOOTH batches (raw behind it, faint); `baselines` (label ->
    success rate) are dashed lines on the success panel, e.g. J.C.-only, which trains nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("plot_runs needs at least one run")
    fig, axes = plt.subplots(1, len(CURVES), figsize=(5 * len(CURVES), 3.6))
    for ax, (name, label) in zip(axes, CURVES):
        for i, (run_label, run_dir) in enumerate(runs.items()):
            frames, values = read_scalar(run_dir, name)
            if not frames:
                continue
            x, color = [f / 1e6 for f in frames], f"C{i}"
            if len(frames) < 30:
                ax.plot(x, values, label=run_label, marker="o", color=color)
            else:
                ax.plot(x, values, color=color, alpha=0.2, linewidth=0.5)
                ax.plot(x, moving_average(values, SMOOTH), label=run_label, color=color)
        ax.set_xlabel("frames (M)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for i, (label, rate) in enumerate((baselines or {}).items()):
        axes[0].axhline(rate, linestyle="--", color=f"C{len(runs) + i}", label=label)
    axes[0].legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
