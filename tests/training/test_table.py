"""`tasktokens table`: cells resume and are skipped when done; the aggregate and its convergence
ratio are right on hand-made cells."""

import json
from pathlib import Path

import pytest

from tasktokens.checkpoints import load_checkpoint
from tasktokens.names import EVAL_METHODS, TRAINABLE_TASKS
from tasktokens.training import table as tb
from tasktokens.training.ppo import PPOConfig
from tasktokens.training.task_tokens import TaskTokensConfig, train_task

SMALL = TaskTokensConfig(num_envs=2, encoder_hidden=(16,), critic_hidden=(16,), mlp_hidden=(16,), eval_envs=1,
                         eval_steps=40, ppo=PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1))


def test_a_cell_resumes_what_a_stopped_session_left_and_a_done_cell_is_skipped(tmp_path):
    cell = tb.Cell("direction", "ppo", 0)
    run = cell.run_dir(tmp_path)
    train_task("direction", "ppo", run, SMALL, seed=0, progress=False)  # a session stopped at 64 frames
    record = tb.run_cell(cell, tmp_path, 128, SMALL, eval_envs=2, progress=False)
    assert record["budget"] == 128 and record["windows"] >= 2 and 0 <= record["success_rate"] <= 1
    assert record["naturalness"] > 0
    assert load_checkpoint(run / "checkpoint.pt")["frames"] == 128  # it went on from 64, to the budget
    policy = load_checkpoint(run / "policy.pt")  # the policy it was evaluated from, kept
    assert policy["policy_only"] and policy["frames"] == 128 and "optimizer" not in policy
    (run / "policy.pt").unlink()  # as a cell done before cells exported their policy
    assert tb.run_cell(cell, tmp_path, 128, SMALL, eval_envs=2, progress=False) == record and (run / "policy.pt").exists()
    stamp = (run / "checkpoint.pt").stat().st_mtime_ns
    assert tb.run_cell(cell, tmp_path, 128, SMALL, eval_envs=2, progress=False) == record  # done: skipped
    assert (run / "checkpoint.pt").stat().st_mtime_ns == stamp
    assert tb.run_cell(cell, tmp_path, 128, SMALL, eval_envs=3, progress=False)["eval_envs"] == 3  # other eval: redone
    died = tb.run_cell(cell, tmp_path, 64, SMALL, eval_envs=3, progress=False)  # a smaller budget than its run
    assert died["status"] == "died" and "more than the budget" in died["error"]


def test_a_cell_is_redone_on_a_bfm_of_another_actuation_and_its_row_says_so(tmp_path, tiny_bfm_path,
                                                                           tiny_amp_bfm_path):
    """PPO runs no BFM, so its cell's identity also holds the actuation the table's BFM names: a cell
    done on the default is not taken as done for an amp BFM (its checkpoint then refuses to resume
    on the other actuation, and the cell is reported, not retrained over)."""
    cell = tb.Cell("direction", "ppo", 0)
    done = tb.run_cell(cell, tmp_path, 64, SMALL, tiny_bfm_path, eval_envs=1, progress=False)
    assert done["actuation"] == "deepmimic"
    (cell.run_dir(tmp_path) / "eval.json").write_text(json.dumps({k: v for k, v in done.items() if k != "actuation"}))
    assert tb.run_cell(cell, tmp_path, 64, SMALL, tiny_bfm_path, eval_envs=1, progress=False) == done  # the default
    other = tb.run_cell(cell, tmp_path, 64, SMALL, tiny_amp_bfm_path, eval_envs=1, progress=False)
    assert other["status"] == "died" and "trained on the 'deepmimic' actuation; this env has 'amp'" in other["error"]
    (cell.run_dir(tmp_path) / "eval.json").write_text(json.dumps({**done, "actuation": "amp"}))
    row = tb.aggregate(tmp_path, [cell])["direction"]["ppo"]
    assert row["bfm"] == "none (amp)"


def test_a_jc_only_cell_evaluates_without_training(tmp_path, tiny_bfm_path):
    record = tb.run_cell(tb.Cell("reach", "jc_only", 0), tmp_path, 10**6, SMALL, tiny_bfm_path, eval_envs=2,
                         progress=False)
    assert record["budget"] == 0 and record["method"] == "jc_only" and record["windows"] > 0
    assert not (tmp_path / "reach" / "jc_only" / "seed0" / "checkpoint.pt").exists()


def test_a_cell_that_dies_is_recorded_and_reported(tmp_path):
    record = tb.run_cell(tb.Cell("direction", "task_tokens", 0), tmp_path, 64, SMALL, tmp_path / "no_bfm.pt",
                         progress=False)
    assert record["status"] == "died" and "no BFM checkpoint" in record["error"]
    row = tb.aggregate(tmp_path, [tb.Cell("direction", "task_tokens", 0)])["direction"]["task_tokens"]
    assert row["seeds"] == 0 and "no BFM checkpoint" in row["died"][0]


def test_a_stop_signal_turned_into_another_error_stops_the_table_without_marking_the_cell(
        tmp_path, monkeypatch, stop_inside_a_library):
    monkeypatch.setattr("tasktokens.training.task_tokens.train_task", stop_inside_a_library)
    with pytest.raises(SystemExit, match="signal 15"):
        tb.run_cell(tb.Cell("direction", "ppo", 0), tmp_path, 64, SMALL, progress=False)
    assert not (tmp_path / "direction" / "ppo" / "seed0" / "cell.json").exists()


def _cell(root: Path, method: str, seed: int, success: float, curve: list[tuple[int, float]]) -> None:
    run = tb.Cell("strike", method, seed).run_dir(root)
    (run / "ppo" / "scalars").mkdir(parents=True)
    (run / "eval.json").write_text(json.dumps({"success_rate": success, "windows": 256.0, "fall_rate": 0.1,
                                               "budget": 400, "wall_seconds": 600.0, "naturalness": success,
                                               "bfm": None if method == "ppo" else "tiny0"}))
    (run / "ppo" / "scalars" / "eval_success_rate.csv").write_text("".join(f"{f},{v}\n" for f, v in curve))


def test_the_aggregate_and_the_convergence_ratio_on_hand_made_cells(tmp_path):
    _cell(tmp_path, "task_tokens", 0, 0.5, [(100, 0.2), (200, 0.5), (400, 0.5)])
    _cell(tmp_path, "task_tokens", 1, 0.7, [(100, 0.2), (200, 0.6), (400, 0.7)])  # mean curve 0.2, 0.55, 0.6
    _cell(tmp_path, "ppo", 0, 0.6, [(100, 0.1), (200, 0.3), (400, 0.6)])
    cells = tb.cells(["strike"], ["task_tokens", "ppo"], 2, 1)[:3]  # TT seeds 0, 1; PPO seed 0
    _cell(tmp_path, "ppo", 7, 0.0, [(100, 0.0)])  # a cell of another table in the same root: not counted
    table = tb.aggregate(tmp_path, cells, 400)["strike"]
    tt, ppo = table["task_tokens"], table["ppo"]
    assert tt["success"] == pytest.approx(0.6) and tt["std"] == pytest.approx(0.1) and tt["seeds"] == 2
    assert tt["windows"] == 512 and tt["wall_minutes"] == pytest.approx(10.0)
    assert tt["frames_to_90"] == 200 and ppo["frames_to_90"] == 400  # 90% of 0.6 = 0.54
    assert tt["convergence_ratio"] == pytest.approx(1.0) and ppo["convergence_ratio"] == pytest.approx(2.0)
    out = tmp_path / "TABLE.md"
    tb.write_table({"strike": table}, out, "tasktokens table --tasks strike", "tiny")
    text = out.read_text()
    assert "| Task Tokens (+J.C.) | tiny0 | 2 | 60.0 +- 10.0 | - | 76.6 +- 3.5 | 0.600 | 512 | 400 | 10 |" in text
    assert "| PPO from scratch | none | 1 |" in text  # PPO from scratch runs no BFM
    assert "| 400 | 2.00 |" in text and (tmp_path / "TABLE_strike_convergence.png").exists()


def test_no_convergence_figure_when_task_tokens_final_success_is_below_the_curves_resolution_or_zero(tmp_path):
    _cell(tmp_path, "task_tokens", 0, 0.004, [(0, 0.0), (100, 0.0)])  # 0.4%: half a window of 128
    _cell(tmp_path, "ppo", 0, 0.004, [(0, 0.0078), (100, 0.0)])  # an untrained policy's one window
    for method in ("task_tokens", "ppo"):
        (tb.Cell("strike", method, 0).run_dir(tmp_path) / "ppo" / "scalars" / "eval_windows.csv").write_text(
            "0,128.0\n100,128.0\n")
    table = tb.aggregate(tmp_path, tb.cells(["strike"], ["task_tokens", "ppo"], 1, 1), 400)["strike"]
    assert table["ppo"].get("frames_to_90") is None and table["ppo"].get("convergence_ratio") is None
    assert "below one window" in table["task_tokens"]["convergence_note"]
    tb.write_table({"strike": table}, tmp_path / "TABLE.md", "tasktokens table", "tiny")
    assert "no convergence figure" in (tmp_path / "TABLE.md").read_text()
    (tb.Cell("strike", "task_tokens", 0).run_dir(tmp_path) / "eval.json").write_text(json.dumps(
        {"success_rate": 0.0, "windows": 256.0, "fall_rate": 0.1, "budget": 400, "wall_seconds": 600.0}))
    table = tb.aggregate(tmp_path, tb.cells(["strike"], ["task_tokens", "ppo"], 1, 1), 400)["strike"]
    assert "final success is 0" in table["task_tokens"]["convergence_note"] and "frames_to_90" not in table["ppo"]


def test_cells_give_task_tokens_and_ppo_more_seeds():
    cells = tb.cells(["reach"], ["task_tokens", "ppo", "finetune", "jc_only"], 3, 1)
    assert [(c.method, c.seed) for c in cells] == [("task_tokens", 0), ("task_tokens", 1), ("task_tokens", 2),
                                                    ("ppo", 0), ("ppo", 1), ("ppo", 2), ("finetune", 0), ("jc_only", 0)]
    with pytest.raises(ValueError, match="unknown methods"):
        tb.cells(["reach"], ["amp"], 1, 1)


def test_the_table_shows_every_cell_under_its_root_not_only_the_asked_ones(tmp_path):
    for task, method, seed in [("strike", "task_tokens", 1), ("direction", "ppo", 2)]:
        tb.Cell(task, method, seed).run_dir(tmp_path).mkdir(parents=True)
    (tmp_path / "strike" / "ppo" / "seed_old").mkdir(parents=True)  # not a cell: ignored
    (tmp_path / "steering_ood" / "ppo" / "seed0").mkdir(parents=True)  # not a task: ignored
    shown = tb.table_cells(tmp_path, ["reach"])
    grid = [(t, m, 0) for t in ("direction", "reach", "strike") for m in EVAL_METHODS]  # every method: a row
    assert [(c.task, c.method, c.seed) for c in shown] == sorted(
        grid + [("strike", "task_tokens", 1), ("direction", "ppo", 1 + 1)],
        key=lambda c: (TRAINABLE_TASKS.index(c[0]), EVAL_METHODS.index(c[1]), c[2]))
    assert tb.table_command(shown, 400, 256, "R", "T.md", None) == (
        f"tasktokens table --tasks direction,reach,strike --methods {','.join(EVAL_METHODS)} --seeds 3 "
        "--other-seeds 1 --frames 400 --eval-envs 256 --root R --out T.md")
