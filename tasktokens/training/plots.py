"""Figures from training runs: success and return against frames, one line per method.

Reads the torchrl CSVLogger files a run writes (<run>/ppo/scalars/<name>.csv, "step,value" rows),
so a plot can be redrawn at any time, also of a run still going. A method given several runs (its
seeds) is drawn as their mean, with a band of +-1 standard deviation across them, as the paper's
curves are.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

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


def read_runs(run_dirs: Sequence[str | Path], name: str) -> tuple[list[float], np.ndarray]:
    """(frames, values of shape (runs, frames)) of one scalar over several runs, on the frames every
    one of them logged (a run still going, or stopped early, cuts the others to its length)."""
    series = [dict(zip(*read_scalar(d, name))) for d in run_dirs]
    frames = sorted(set.intersection(*(set(s) for s in series))) if series else []
    return frames, np.array([[s[f] for f in frames] for s in series]).reshape(len(series), len(frames))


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


def plot_runs(runs: dict[str, str | Path | Sequence[str | Path]], out: str | Path, title: str = "",
              baselines: dict[str, float] | None = None) -> Path:
    """One panel per curve (success, return), one line per label: its run directory, or the mean of
    its runs (seeds) with a +-1 std band. The per-batch return is smoothed over SMOOTH batches (the
    raw mean behind it, faint); `baselines` (label -> success rate) are dashed lines on the success
    panel, e.g. J.C.-only, which trains nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("plot_runs needs at least one run")
    runs = {label: [dirs] if isinstance(dirs, (str, Path)) else list(dirs) for label, dirs in runs.items()}
    missing = [str(d) for dirs in runs.values() for d in dirs if not Path(d).is_dir()]
    if missing:
        raise FileNotFoundError(f"no such run directory: {', '.join(missing)}")
    fig, axes = plt.subplots(1, len(CURVES), figsize=(5 * len(CURVES), 3.6))
    for ax, (name, label) in zip(axes, CURVES):
        for i, (run_label, run_dirs) in enumerate(runs.items()):
            frames, values = read_runs(run_dirs, name)
            if not frames:
                continue
            x, color = [f / 1e6 for f in frames], f"C{i}"
            smooth = len(frames) >= 30
            if smooth:
                ax.plot(x, values.mean(0), color=color, alpha=0.2, linewidth=0.5)
                values = np.array([moving_average(list(v), SMOOTH) for v in values])
            mean = values.mean(0)
            line_label = run_label if len(run_dirs) == 1 else f"{run_label} ({len(run_dirs)} runs)"
            ax.plot(x, mean, label=line_label, color=color, marker=None if smooth else "o")
            if len(run_dirs) > 1:
                std = values.std(0)
                ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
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
