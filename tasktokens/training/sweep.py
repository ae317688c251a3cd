"""Out-of-distribution evaluation: a policy over a grid of friction and gravity scales, untrained
for them (SPEC section 4, the paper's friction/gravity figure), with the physics transforms.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

from tasktokens.envs.transforms import FrictionPerturbation, GravityPerturbation
from tasktokens.training.task_eval import evaluate_task


def sweep(policy, make_eval_env, frictions: Sequence[float], gravities: Sequence[float]) -> list[dict]:
    """One evaluation per (friction, gravity) pair; `make_eval_env(transforms)` builds the eval env."""
    if not frictions or not gravities:
        raise ValueError("the sweep needs at least one friction and one gravity scale")
    rows = []
    for friction in frictions:
        for gravity in gravities:
            env = make_eval_env((FrictionPerturbation(friction), GravityPerturbation(gravity)))
            rows.append({"friction": friction, "gravity": gravity, **evaluate_task(policy, env)})
            env.close()
    return rows


def write_sweep(results: dict[str, list[dict]], out_dir: str | Path) -> list[Path]:
    """sweep.csv, sweep.json and sweep.png (success vs friction at the nominal gravity, and vs gravity
    at the nominal friction, one line per policy) from {label: sweep rows}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [{"policy": label, **row} for label, policy_rows in results.items() for row in policy_rows]
    with open(out_dir / "sweep.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out_dir / "sweep.json").write_text(json.dumps(results, indent=1))
    _plot(results, out_dir / "sweep.png")
    return [out_dir / name for name in ("sweep.csv", "sweep.json", "sweep.png")]


def sweep_lines(results: dict[str, list[dict]]) -> list[tuple[int, str, list[float], list[float]]]:
    """(panel, label, x, success) for every line of the plot: panel 0 draws success against
    friction, one line per policy and gravity; panel 1 against gravity, one per policy and friction.
    Together they hold every grid point, not only the rows through nominal physics."""
    lines = []
    for label, rows in results.items():
        for panel, (x_key, other) in enumerate((("friction", "gravity"), ("gravity", "friction"))):
            for value in sorted({r[other] for r in rows}):
                points = sorted((r[x_key], r["success_rate"]) for r in rows if r[other] == value)
                lines.append((panel, f"{label}, {other} x{value:g}", *map(list, zip(*points))))
    return lines


def _plot(results: dict[str, list[dict]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    colors = {label: f"C{i}" for i, label in enumerate(results)}
    styles, drawn = ("-", "--", ":", "-."), {}
    for panel, label, xs, ys in sweep_lines(results):
        policy = label.rsplit(", ", 1)[0]
        k = drawn[panel, policy] = drawn.get((panel, policy), -1) + 1  # this policy's k-th line in the panel
        axes[panel].plot(xs, ys, marker="o", color=colors[policy], linestyle=styles[k % len(styles)], label=label)
    axes[0].set_xlabel("friction scale (one line per gravity scale)")
    axes[1].set_xlabel("gravity scale (one line per friction scale)")
    axes[0].set_ylabel("success rate")
    for ax in axes:
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


