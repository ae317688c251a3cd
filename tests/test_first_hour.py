"""What a new user meets in the first hour: progress and summaries that say what happens, listings
of tasks and prompts, extras checked before any work, a sweep plot with every point, and a README
snippet that builds the same run as the command line."""

import importlib.util
import re
import warnings
from pathlib import Path

import pytest

from tasktokens.cli import main
from tasktokens.names import TRAINABLE_TASKS
from tasktokens.training.ppo import whole_batches
from tasktokens.training.sweep import sweep_lines

README = Path(__file__).resolve().parents[1] / "README.md"


def test_a_run_ends_at_its_bar_total_without_warnings_and_a_rerun_says_it_is_complete(tmp_path, capsys):
    assert whole_batches(1_000_000, 2048) == 1_001_472 and whole_batches(4096, 2048) == 4096
    argv = ["train", "--task", "direction", "--method", "ppo", "--envs", "2", "--frames", "100", "--eval-envs", "1",
            "--run-dir", str(tmp_path / "run")]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        main(argv)
    assert not [w for w in caught if "divisible" in str(w.message)]  # torchrl's frames warning
    out, err = capsys.readouterr()
    assert "100 frames rounded up to 128: whole batches of 64" in err
    assert "evaluating the untrained policy first" in err
    assert "direction / ppo after 128 frames: eval success" in out and "{" not in out  # no raw stats dict
    main(argv)
    out = capsys.readouterr().out
    assert "is already complete at 128 frames" in out and "eval success" in out


def test_the_tasks_and_the_shipped_prompts_are_listed(capsys):
    from tasktokens.envs.text import shipped

    main(["tasks"])
    out = capsys.readouterr().out
    for name in TRAINABLE_TASKS:
        assert re.search(rf"^{name}\n  goal: .+\n  success: .+", out, re.M), name
    assert "tracking" not in out and "upright" not in out
    main(["prompts"])
    out = capsys.readouterr().out
    assert all(f"  {p}\n" in out for p in shipped()) and f"{len(shipped())} prompts" in out


def test_extras_are_checked_before_any_work(monkeypatch, tmp_path, cli_fails):
    real = importlib.util.find_spec
    missing = {"imageio_ffmpeg", "gymnasium"}
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in missing else real(name, *a))
    cli_fails(["render", "--jc", "direction", str(tmp_path / "x.mp4")], r"needs the \[video\] extra")
    cli_fails(["bench", "--sizes", "2"], r"needs the \[bench\] extra .*--no-gym")
    assert not (tmp_path / "x.mp4").exists()


def test_the_sweep_plot_draws_every_grid_point():
    rows = [{"friction": f, "gravity": g, "success_rate": f * g} for f in (0.4, 1.0) for g in (1.0, 1.5)]
    lines = sweep_lines({"tt": rows})
    for panel, x_key in ((0, "friction"), (1, "gravity")):
        points = {(x, y) for p, _, xs, ys in lines if p == panel for x, y in zip(xs, ys)}
        assert len([line for line in lines if line[0] == panel]) == 2
        assert {(r[x_key], r["success_rate"]) for r in rows} == points  # the 0.4 x 1.5 corner included
    assert (0.4, 0.6000000000000001) in {(x, y) for p, _, xs, ys in lines if p == 0 for x, y in zip(xs, ys)}


def test_the_readme_snippet_builds_the_run_the_command_line_builds(tiny_bfm_path, monkeypatch):
    """The README's Python block, run with the tiny BFM, gives the CLI's sigma, critic and PPO settings."""
    import tasktokens.modules as modules
    import tasktokens.training.ppo as ppo
    import tasktokens.training.task_eval as task_eval
    from tasktokens.envs import make_env
    from tasktokens.training.task_tokens import TaskTokensConfig, make_networks

    code = README.read_text().split("## Use", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    seen = {}
    real_load = modules.load_bfm
    monkeypatch.setattr(modules, "load_bfm", lambda *a, **k: real_load(tiny_bfm_path))
    monkeypatch.setattr(ppo, "train_ppo", lambda env, actor, critic, config, *a, **k: seen.update(
        actor=actor, critic=critic, config=config, loss=k["loss"]))
    monkeypatch.setattr(task_eval, "evaluate_task", lambda *a, **k: {})
    exec(compile(code, str(README), "exec"), {})
    config = TaskTokensConfig()
    cli_actor, cli_critic = make_networks("task_tokens", make_env("direction", 2, priors="jc"), config, tiny_bfm_path)
    assert seen["config"] == config.ppo.__class__(**{**config.ppo.__dict__, "total_frames": seen["config"].total_frames})
    shapes = lambda m: [tuple(p.shape) for p in m.parameters() if p.requires_grad]  # noqa: E731
    assert shapes(seen["actor"]) == shapes(cli_actor) and shapes(seen["critic"]) == shapes(cli_critic)
    from tasktokens.modules.actors import BFMPolicyHead

    sigma = lambda actor: next(m for m in actor.modules() if isinstance(m, BFMPolicyHead)).log_std  # noqa: E731
    assert sigma(seen["actor"]) == sigma(cli_actor) == config.bfm_log_std
    assert seen["loss"].clip_epsilon == pytest.approx(config.ppo.clip_epsilon)
