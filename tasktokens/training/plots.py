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


def plot_runs(runs: dict[str, str | Path], out: str | Path, title: str = "") -> Path:
    """One panel per curve (success, return), one line per run (label -> run directory); writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("plot_runs needs at least one run")
    fig, axes = plt.subplots(1, len(CURVES), figsize=(5 * len(CURVES), 3.6))
    for ax, (name, label) in zip(axes, CURVES):
        for run_label, run_dir in runs.items():
            frames, values = read_scalar(run_dir, name)
            if frames:
                ax.plot([f / 1e6 for f in frames], values, label=run_label, marker="o" if len(frames) < 30 else None)
        ax.set_xlabel("frames (M)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
