"""The paper's table on our stack: task x method x seed cells at a fixed frame budget, then
TABLE.md and one convergence plot per task.

A cell is one run directory (root/task/method/seed<k>): `run_cell` trains it (resuming what a
stopped session left) and evaluates its final policy on `EVAL_WINDOWS`+ windows into eval.json;
a cell whose eval.json is of the asked budget is skipped. J.C.-only trains nothing: its cell is the
evaluation alone. A cell that dies is recorded in cell.json with its error, and reported, not
dropped. `aggregate` reads the cells back: success mean and std over seeds (the population std,
as `tasktokens eval` reports it), the paper's figure beside it, frames and wall time, and the
convergence claim as a ratio: the frames each method's mean eval curve needs to reach 90% of Task
Tokens' final success, over the frames Task Tokens needs.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tasktokens.names import DEFAULT_ACTUATION, EVAL_METHODS, TRAINABLE_TASKS
from tasktokens.stopping import interrupt_behind
from tasktokens.training.plots import plot_runs, read_runs

LABELS = {"task_tokens": "Task Tokens (+J.C.)", "ppo": "PPO from scratch", "finetune": "full fine-tune",
          "jc_only": "J.C. only"}
# SPEC section 1: success (%) mean +- std over 5 seeds, ~120M frames; J.C. only has no std.
PAPER = {
    "reach": {"task_tokens": (94.88, 1.99), "jc_only": (24.77, None), "finetune": (93.70, 4.59), "ppo": (89.90, 3.25)},
    "direction": {"task_tokens": (99.26, 0.79), "jc_only": (2.19, None), "finetune": (99.10, 1.29), "ppo": (97.74, 1.40)},
    "steering": {"task_tokens": (88.69, 4.04), "jc_only": (3.83, None), "finetune": (87.44, 6.79), "ppo": (32.64, 40.21)},
    "long_jump": {"task_tokens": (99.75, 0.57), "finetune": (47.36, 54.78), "ppo": (61.91, 52.26)},
    "strike": {"task_tokens": (76.61, 3.49), "finetune": (83.07, 5.71), "ppo": (81.36, 1.41)},
}
EVAL_WINDOWS = 256
SEEDED_METHODS = ("task_tokens", "ppo")  # the methods of `--seeds`; the others have `--other-seeds`
CONVERGENCE_SHARE = 0.9


@dataclass(frozen=True)
class Cell:
    task: str
    method: str
    seed: int

    def run_dir(self, root: Path) -> Path:
        return Path(root) / self.task / self.method / f"seed{self.seed}"


def cells(tasks: list[str], methods: list[str], seeds: int, other_seeds: int) -> list[Cell]:
    """Task Tokens and PPO with `seeds` seeds, fine-tune and J.C.-only with `other_seeds`."""
    unknown = [m for m in methods if m not in EVAL_METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; the table's are {EVAL_METHODS}")
    return [Cell(t, m, s) for t in tasks for m in methods
            for s in range(seeds if m in SEEDED_METHODS else other_seeds)]


def table_cells(root: Path, tasks: list[str]) -> list[Cell]:
    """The cells TABLE.md shows, in table order (task, method, seed): every cell with a run directory
    under `root` (root/task/method/seed<k>), and seed 0 of every method of each of `tasks` and of the
    tasks found, so that a method not run yet shows as a row without figures. A run of one task or
    method then rewrites the whole table, not a table of its own cells alone."""
    found = {Cell(d.parent.parent.name, d.parent.name, int(d.name[len("seed"):]))
             for d in Path(root).glob("*/*/seed*") if d.is_dir() and d.name[len("seed"):].isdigit()
             and d.parent.parent.name in TRAINABLE_TASKS and d.parent.name in EVAL_METHODS}
    grid = {Cell(t, m, 0) for t in {*tasks, *(c.task for c in found)} for m in EVAL_METHODS}
    return sorted(found | grid, key=lambda c: (TRAINABLE_TASKS.index(c.task), EVAL_METHODS.index(c.method), c.seed))


def table_command(cells_: list[Cell], frames: int, eval_envs: int, root: str, out: str, bfm: str | None) -> str:
    """The `tasktokens table` command that runs (or skips, when done) every one of `cells_`."""
    def seeds(seeded: bool) -> int:
        return 1 + max((c.seed for c in cells_ if (c.method in SEEDED_METHODS) == seeded), default=0)

    tasks = ",".join(dict.fromkeys(c.task for c in cells_))
    methods = ",".join(dict.fromkeys(c.method for c in cells_))
    return (f"tasktokens table --tasks {tasks} --methods {methods} --seeds {seeds(True)} "
            f"--other-seeds {seeds(False)} --frames {frames} --eval-envs {eval_envs} "
            f"--root {root} --out {out}" + (f" --bfm {bfm}" if bfm else ""))


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def _bfm_hash(method: str, bfm_path: str | Path | None) -> str | None:
    """The BFM a cell runs (its hash's first 12 digits); None for PPO from scratch, which runs none."""
    if method == "ppo":
        return None
    from tasktokens.modules.bfm import content_hash, load_bfm

    return content_hash(load_bfm(bfm_path))[:12]


def _ran_on(record: dict) -> str:
    """The BFM a cell's eval ran (its hash's first digits; none for PPO), with the actuation in
    brackets where it is not the default."""
    actuation = record.get("actuation", DEFAULT_ACTUATION)
    return (record.get("bfm") or "none") + ("" if actuation == DEFAULT_ACTUATION else f" ({actuation})")


def run_cell(cell: Cell, root: Path, frames: int, config, bfm_path: str | Path | None = None,
             eval_envs: int = EVAL_WINDOWS, progress: bool = True) -> dict:
    """Train (or resume) and evaluate one cell; returns its eval.json record. Skipped when its
    eval.json is of this budget, BFM and evaluation size; a failure is written to cell.json and
    returned; a cell another process holds is left to it (status "busy"). Its wall time is the
    training's over all sessions (from the checkpoint; None when an older checkpoint left it
    unknown) plus this evaluation's. A trained cell leaves policy.pt beside its checkpoint (the
    policy alone, export_policy), which it is evaluated from and the OOD sweep reads."""
    from tasktokens.checkpoints import RunDirInUse
    from tasktokens.training.naturalness import NaturalnessReference
    from tasktokens.training.ppo import export_policy, whole_batches
    from tasktokens.training.task_eval import evaluate_task
    from tasktokens.modules.bfm import bfm_actuation
    from tasktokens.training.task_tokens import load_eval_policy, train_task

    run_dir = cell.run_dir(root)
    run_dir.mkdir(parents=True, exist_ok=True)
    record = _read_json(run_dir / "cell.json")
    training_seconds: float | None = 0.0  # J.C.-only trains nothing
    try:
        wanted = {"budget": 0 if cell.method == "jc_only" else frames, "bfm": _bfm_hash(cell.method, bfm_path),
                  "eval_envs": eval_envs, "actuation": bfm_actuation(bfm_path)}  # PPO's too: no hash to tell it
        done = {"actuation": DEFAULT_ACTUATION, **_read_json(run_dir / "eval.json")}  # older cells ran the default
        if all(done.get(k) == v for k, v in wanted.items()):
            if (run_dir / "checkpoint.pt").exists() and not (run_dir / "policy.pt").exists():
                export_policy(run_dir / "checkpoint.pt", run_dir / "policy.pt")  # a cell done before exports
            return done
        if cell.method != "jc_only":
            config = replace(config, ppo=replace(config.ppo, total_frames=frames))
            trained = train_task(cell.task, cell.method, run_dir, config, bfm_path=bfm_path, seed=cell.seed,
                                 progress=progress)
            if trained["frames"] > whole_batches(frames, config.ppo.frames_per_batch):
                raise ValueError(f"{run_dir} holds a run of {trained['frames']:,} frames, more than the budget "
                                 f"{frames:,}: use another --root for a smaller budget")
            training_seconds = trained["run_seconds"]
        start = time.perf_counter()
        checkpoint = None if cell.method == "jc_only" else export_policy(run_dir / "checkpoint.pt",
                                                                          run_dir / "policy.pt")
        policy = load_eval_policy(checkpoint, cell.task if checkpoint is None else None, bfm_path)
        result = evaluate_task(policy.actor, policy.eval_env(eval_envs, cell.seed), naturalness=NaturalnessReference())
    except RunDirInUse as e:  # another `tasktokens table` runs this cell now: leave it to that one
        return {"status": "busy", "error": str(e)}
    except Exception as e:  # reported in the table, not dropped
        stop = interrupt_behind(e)
        if stop is not None:  # a stop (SIGTERM, Ctrl-C) that a library's cleanup turned into another error
            raise stop from e
        record.update(status="died", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(limit=5))
        (run_dir / "cell.json").write_text(json.dumps(record, indent=1))
        return record
    wall = None if training_seconds is None else training_seconds + time.perf_counter() - start
    record.update(status="done", wall_seconds=wall)
    (run_dir / "cell.json").write_text(json.dumps(record, indent=1))
    out = {**{k: float(v) for k, v in result.items()}, **wanted, "wall_seconds": wall,
           "task": cell.task, "method": cell.method, "seed": cell.seed}
    (run_dir / "eval.json").write_text(json.dumps(out, indent=1))
    return out


def frames_to_reach(frames: list[float], curve: np.ndarray, level: float) -> float | None:
    """The first logged frame count at which the (mean) curve reaches `level`, or None."""
    reached = np.flatnonzero(np.asarray(curve) >= level)
    return float(frames[reached[0]]) if reached.size else None


def aggregate(root: Path, cells_: list[Cell], frames: int | None = None) -> dict:
    """Per task and method of `cells_`: seeds, success mean/std, windows, frames, wall time,
    failures, and the frames-to-90%-of-Task-Tokens ratio. Only those cells count, and with
    `frames` only evaluations of that budget (J.C.-only's is 0): an earlier run of more seeds or
    another budget in the same root is not mixed in."""
    table: dict = {}
    for task in dict.fromkeys(c.task for c in cells_):
        table[task] = {}
        for method in dict.fromkeys(c.method for c in cells_ if c.task == task):
            dirs = [c.run_dir(root) for c in cells_ if c.task == task and c.method == method]
            budget = None if frames is None else (0 if method == "jc_only" else frames)
            evals = [_read_json(d / "eval.json") for d in dirs]
            evals = [e if budget is None or e.get("budget") == budget else {} for e in evals]
            done = [e for e in evals if "success_rate" in e]
            died = [_read_json(d / "cell.json").get("error") for d, e in zip(dirs, evals) if "success_rate" not in e]
            rates = np.array([e["success_rate"] for e in done])
            averaged = [e["success_rate_1s"] for e in done if "success_rate_1s" in e]
            table[task][method] = {
                "seeds": len(done), "died": [d for d in died if d],
                "success": float(rates.mean()) if done else None, "std": float(rates.std()) if done else None,
                "success_1s": float(np.mean(averaged)) if averaged else None,
                "std_1s": float(np.std(averaged)) if averaged else None,
                "windows": int(sum(e["windows"] for e in done)), "frames": max((e["budget"] for e in done), default=0),
                "wall_minutes": float(np.mean([e["wall_seconds"] for e in done]) / 60)
                if done and all(e.get("wall_seconds") is not None for e in done) else None,
                "fall_rate": float(np.mean([e["fall_rate"] for e in done])) if done else None,
                "naturalness": float(np.mean([e["naturalness"] for e in done])) if done and all(
                    "naturalness" in e for e in done) else None,
                "bfm": ", ".join(sorted({_ran_on(e) for e in done})) if done else "-",
                "dirs": [str(d) for d, e in zip(dirs, evals) if "success_rate" in e],
            }
        _convergence(table[task])
    return table


def _convergence(rows: dict) -> None:
    """Each method's frames to 90% of Task Tokens' final success, and their ratio to Task Tokens'."""
    tt = rows.get("task_tokens")
    if not tt or not tt["dirs"]:
        return
    if not tt["success"]:
        tt["convergence_note"] = "no convergence figure: Task Tokens' final success is 0"
        return
    level = CONVERGENCE_SHARE * tt["success"]
    _, windows = read_runs(tt["dirs"], "eval_windows")
    if windows.size and level < 1 / windows.min():
        tt["convergence_note"] = (f"no convergence figure: 90% of Task Tokens' final success is below one window "
                                  f"of the training curve's {windows.min():.0f}-window evaluations")
        return  # every curve, an untrained one's too, 'reaches' a level below its resolution at once
    for row in rows.values():
        if not row["dirs"]:
            continue
        frames, values = read_runs(row["dirs"], "eval_success_rate")
        row["frames_to_90"] = frames_to_reach(frames, values.mean(0), level) if len(frames) else None
    base = tt.get("frames_to_90")
    for row in rows.values():
        reached = row.get("frames_to_90")
        row["convergence_ratio"] = reached / base if reached is not None and base else None


def _percent(value: float | None, std: float | None = None) -> str:
    if value is None:
        return "-"
    return f"{100 * value:.1f}" + (f" +- {100 * std:.1f}" if std is not None else "")


def _row(method: str, row: dict, paper: tuple[float, float | None] | None) -> str:
    paper_text = "-" if paper is None else f"{paper[0]:.1f}" + (f" +- {paper[1]:.1f}" if paper[1] else "")
    wall = "-" if row["wall_minutes"] is None else f"{row['wall_minutes']:.0f}"
    reached = "-" if row.get("frames_to_90") is None else f"{row['frames_to_90']:,.0f}"
    ratio = "-" if row.get("convergence_ratio") is None else f"{row['convergence_ratio']:.2f}"
    notes = "; ".join([*(f"a seed died: {d}" for d in row["died"]), *filter(None, [row.get("convergence_note")])])
    averaged = "-" if row.get("success_1s") is None else _percent(row["success_1s"], row["std_1s"])
    natural = "-" if row.get("naturalness") is None else f"{row['naturalness']:.3f}"
    return (f"| {LABELS[method]} | {row['bfm']} | {row['seeds']} | {_percent(row['success'], row['std'])} | "
            f"{averaged} | {paper_text} | {natural} | {row['windows']} | {row['frames']:,} | {wall} | "
            f"{_percent(row['fall_rate'])} | {reached} | {ratio} | {notes} |")


def write_table(table: dict, out: Path, command: str, bfm: str) -> None:
    """TABLE.md: one section per task, one row per method; and <table>_<task>_convergence.png beside it."""
    lines = ["# The paper's table on our stack", "",
             f"Every figure: `{command}` (the BFM of the Task Tokens, fine-tune and J.C.-only cells: {bfm}; each "
             "row names the BFM its cells ran, by its hash's first 12 digits, none for PPO from scratch, and the "
             f"humanoid's actuation in brackets where it is not {DEFAULT_ACTUATION!r}). Success "
             f"(%) over the cells' seeds (mean +- population std), {EVAL_WINDOWS}+ evaluation windows per seed; the "
             "paper's figure (5 seeds, ~120M frames) beside it. Convergence: the frames a method's mean eval "
             "curve needs to reach 90% of Task Tokens' final success, over Task Tokens' own (>1: slower than "
             "Task Tokens; - : never reached). Direction and Steering also under our rule on the speed averaged "
             "over one second (the paper's rule is per step, which no gait of the clips keeps inside +-20%). "
             "Naturalness: the mean distance of the evaluation's motion to the nearest motion of the clips "
             "(training/naturalness.py; 0: the clips' own, lower is more human-like).", ""]
    for task, rows in table.items():
        lines += [f"## {task}", "", "| method | BFM | seeds | success (%) | 1 s averaged rule (%) | paper (%) "
                  "| naturalness | windows | frames | wall (min, per seed) | fall rate | frames to 90% of TT | ratio "
                  "| notes |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for method, row in rows.items():
            lines.append(_row(method, row, PAPER.get(task, {}).get(method)))
        curves = {LABELS[m]: row["dirs"] for m, row in rows.items() if row["dirs"] and m != "jc_only"}
        if curves:
            plot = f"{out.stem}_{task}_convergence.png"  # named after the table: a pilot's does not overwrite
            plot_runs(curves, out.parent / plot, title=f"{task}: eval success, seeds as a band")
            lines += ["", f"![{task}]({plot})"]
        lines.append("")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
