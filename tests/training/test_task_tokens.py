import json
from dataclasses import replace

import pytest
import torch

from tasktokens.cli import main
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, content_hash, load_bfm, save_bfm
from tasktokens.training.plots import read_scalar
from tasktokens.training.ppo import PPOConfig
from tasktokens.training.task_tokens import (TaskTokensConfig, load_eval_policy, load_policy, make_networks,
                                             train_task)

TINY = BFMConfig.tiny()
SMALL = TaskTokensConfig(num_envs=4, encoder_hidden=(16,), critic_hidden=(16,), mlp_hidden=(16,), eval_envs=2,
                         eval_steps=70,
                         ppo=PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1))


@pytest.mark.parametrize("method", ["task_tokens", "finetune", "ppo"])
def test_every_method_trains(tmp_path, method):
    torch.manual_seed(0)
    save_bfm(BehaviorFoundationModel(TINY), tmp_path / "bfm.pt")
    out = train_task("direction", method, tmp_path / method, SMALL, bfm_path=tmp_path / "bfm.pt", progress=False)
    assert out["frames"] == 128


@pytest.mark.parametrize("method", ["task_tokens", "ppo"])
def test_a_run_takes_its_bfms_actuation_for_every_method(tmp_path, method, tiny_amp_bfm_path):
    """A run on a BFM of the amp actuation trains and evaluates on it, PPO from scratch too (one row
    of the table, one humanoid); its checkpoint rebuilds the policy on that actuation."""
    from tasktokens.checkpoints import load_checkpoint

    train_task("direction", method, tmp_path / method, SMALL, bfm_path=tiny_amp_bfm_path, progress=False)
    assert load_checkpoint(tmp_path / method / "checkpoint.pt")["metadata"]["actuation"] == "amp"
    policy = load_eval_policy(tmp_path / method / "checkpoint.pt", bfm_path=tiny_amp_bfm_path)
    assert policy.actuation == "amp" and policy.eval_env(2).base_env.actuation == "amp"


def test_a_runs_networks_start_from_its_seed(tmp_path):
    from tasktokens.envs import make_env

    save_bfm(BehaviorFoundationModel(TINY), tmp_path / "bfm.pt")
    env = make_env("direction", 2, seed=0, priors="jc")

    def initial(seed: int, process_state: int) -> list[torch.Tensor]:
        torch.manual_seed(process_state)  # whatever state torch's generator is in
        actor, critic = make_networks("task_tokens", env, SMALL, tmp_path / "bfm.pt", seed)
        return [p.clone() for p in (*actor.parameters(), *critic.parameters()) if p.requires_grad]

    first, again, other = initial(0, 11), initial(0, 22), initial(1, 11)
    assert all(torch.equal(a, b) for a, b in zip(first, again))
    assert not all(torch.equal(a, b) for a, b in zip(first, other))


def test_unknown_method():
    with pytest.raises(ValueError, match="method"):
        train_task("direction", "telepathy", "unused")


def test_paper_config():
    paper = TaskTokensConfig.paper()
    assert paper.num_envs == 1024 and paper.ppo.minibatch == 4096 and paper.ppo.lr == 2e-5
    assert paper.bfm_log_std is None and TaskTokensConfig().bfm_log_std == -4.0  # the BFM's sigma / the CPU default


EVALUATED = replace(SMALL, ppo=replace(SMALL.ppo, total_frames=192, eval_every_frames=128))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny Task Tokens run with periodic evaluation, and its BFM."""
    root = tmp_path_factory.mktemp("trained")
    torch.manual_seed(0)
    save_bfm(BehaviorFoundationModel(TINY), root / "bfm.pt")
    out = train_task("direction", "task_tokens", root / "run", EVALUATED, bfm_path=root / "bfm.pt", progress=False)
    return root, out


def test_training_evaluates_logs_and_plots(trained):
    root, out = trained
    frames, values = read_scalar(root / "run", "eval_success_rate")
    assert frames == [0.0, 128.0, 192.0]  # before training, at the interval, at the end
    assert all(0.0 <= v <= 1.0 for v in values) and out["eval_windows"] == 2  # one 70-step window per env
    assert (root / "run" / "curves.png").stat().st_size > 10_000


def test_a_checkpoint_rebuilds_its_policy_and_refuses_another_bfm(trained):
    root, _ = trained
    actor, meta = load_policy(root / "run" / "checkpoint.pt")
    assert meta["task"] == "direction" and meta["method"] == "task_tokens" and meta["frames"] == 192
    record = torch.load(root / "run" / "checkpoint.pt", weights_only=False)
    for name, value in record["actor"].items():
        assert torch.equal(actor.state_dict()[name], value)
    value_count = next(v for k, v in record["critic"].items() if k.endswith("targets.count"))
    assert value_count == 192  # the value-target statistics moved with every frame trained on
    torch.manual_seed(1)
    save_bfm(BehaviorFoundationModel(TINY), root / "other.pt")
    with pytest.raises(ValueError, match="trained against BFM"):
        load_policy(root / "run" / "checkpoint.pt", bfm_path=root / "other.pt")
    with pytest.raises(ValueError, match="not a task checkpoint"):
        load_policy(root / "bfm.pt")


def test_an_exported_policy_acts_as_its_checkpoint_and_cannot_be_resumed(trained, tmp_path, capsys, cli_fails):
    from tasktokens.envs import make_env
    from tasktokens.training.ppo import export_policy

    root, _ = trained
    checkpoint = root / "run" / "checkpoint.pt"
    main(["export-policy", str(checkpoint), str(tmp_path / "policy.pt")])
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "policy.pt").stat().st_size < checkpoint.stat().st_size / 2  # no critic, no Adam moments
    (full, meta), (exported, meta_exported) = load_policy(checkpoint), load_policy(tmp_path / "policy.pt")
    assert meta_exported == meta
    td = make_env("direction", 3, seed=1).reset()
    assert torch.equal(full(td.clone())["loc"], exported(td.clone())["loc"])
    with pytest.raises(ValueError, match="onto itself"):
        export_policy(checkpoint, checkpoint)
    with pytest.raises(ValueError, match="holds no policy"):
        export_policy(root / "bfm.pt", tmp_path / "bfm_policy.pt")
    (tmp_path / "resume").mkdir()
    (tmp_path / "policy.pt").rename(tmp_path / "resume" / "checkpoint.pt")
    with pytest.raises(ValueError, match="policy export"):
        train_task("direction", "task_tokens", tmp_path / "resume", EVALUATED, bfm_path=root / "bfm.pt", progress=False)
    cli_fails(["export-policy", str(root / "missing.pt"), str(tmp_path / "x.pt")], "no checkpoint at")


def test_eval_policies_of_a_checkpoint_and_of_the_jc_baseline(trained):
    root, _ = trained
    checkpoint, bfm = root / "run" / "checkpoint.pt", root / "bfm.pt"
    assert load_eval_policy(checkpoint)[1:] == ("direction", "task_tokens", "jc", "deepmimic")
    assert load_eval_policy(None, "reach", bfm)[1:] == ("reach", "jc_only", "jc", "deepmimic")
    assert load_eval_policy(checkpoint).eval_env(2).base_env.actuation == "deepmimic"
    for both_or_neither in ((checkpoint, "direction"), (None, None)):
        with pytest.raises(ValueError, match="not both or neither"):
            load_eval_policy(*both_or_neither)


def test_cli_eval_sweep_and_plot(trained, tmp_path, capsys, cli_fails):
    root, _ = trained
    checkpoint = str(root / "run" / "checkpoint.pt")
    main(["eval", checkpoint, "--envs", "2", "--out", str(tmp_path / "eval.json")])
    assert json.loads((tmp_path / "eval.json").read_text())["windows"] == 4  # 300 steps: two windows per env
    main(["eval", checkpoint, checkpoint, "--envs", "2", "--out", str(tmp_path / "seeds.json")])
    seeds = json.loads((tmp_path / "seeds.json").read_text())
    assert len(seeds["runs"]) == 2 and seeds["success_rate_std"] == 0.0  # the same run twice
    assert seeds["success_rate"] == seeds["runs"][0]["success_rate"]
    main(["sweep", checkpoint, "--jc", "direction", "--bfm", str(root / "bfm.pt"), "--envs", "2",
          "--friction", "0.4,1.0", "--gravity", "1.5", "--out", str(tmp_path / "sweep")])
    results = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert list(results) == ["direction/task_tokens", "direction/jc_only"]  # one line each in the plot
    assert [(r["friction"], r["gravity"]) for r in results["direction/jc_only"]] == [(0.4, 1.5), (1.0, 1.5)]
    assert (tmp_path / "sweep" / "sweep.png").exists() and (tmp_path / "sweep" / "sweep.csv").exists()
    main(["plot", f"tt={root / 'run'}", "--baseline", f"J.C. only={tmp_path / 'eval.json'}",
          "--out", str(tmp_path / "curves.png")])
    assert (tmp_path / "curves.png").exists()
    main(["plot", f"tt seeds={root / 'run'},{root / 'run'}", "--out", str(tmp_path / "seeds.png")])
    assert (tmp_path / "seeds.png").exists()
    cli_fails(["plot", f"tt={root / 'missing'}", "--out", str(tmp_path / "x.png")], "no such run directory")
    cli_fails(["eval", checkpoint, "--jc", "direction"], "not both")
    cli_fails(["sweep"], "CHECKPOINTs")
    cli_fails(["eval", str(root / "bfm.pt")], "not a task checkpoint")
    cli_fails(["sweep", checkpoint, "--friction", "-1", "--envs", "1"], "scale factors must be positive")


def test_eval_tracking_reads_the_bfm_inside_a_task_checkpoint(trained, tmp_path, cli_fails):
    root, _ = trained
    train_task("direction", "finetune", tmp_path / "finetune", SMALL, bfm_path=root / "bfm.pt", progress=False)
    train_task("direction", "ppo", tmp_path / "ppo", SMALL, progress=False)
    base = content_hash(load_bfm(root / "bfm.pt"))
    for checkpoint, unchanged in ((root / "run", True), (tmp_path / "finetune", False)):
        main(["eval-tracking", str(checkpoint / "checkpoint.pt"), "--steps", "3", "--out", str(tmp_path / "t.json")])
        report = json.loads((tmp_path / "t.json").read_text())
        assert (report["bfm_hash"] == base) == unchanged  # Task Tokens' BFM is the one it was given
        assert set(report["summary"]) == {"full", "sparse", "pelvis_t+10"}
    cli_fails(["eval-tracking", str(tmp_path / "ppo" / "checkpoint.pt")], "has no BFM to track with")
    cli_fails(["eval-tracking", str(root / "bfm.pt"), "--steps", "0"], "--steps: must be >= 1")
    cli_fails(["eval-tracking", str(root / "bfm.pt"), "--bfm", str(root / "bfm.pt")], "--bfm is for a task checkpoint")


def test_render_writes_an_mp4(trained, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import mujoco

    try:
        mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16).close()
    except Exception as e:  # no headless OpenGL (EGL) on this machine
        pytest.skip(f"no headless OpenGL here: {e}")
    root, _ = trained
    out = tmp_path / "direction.mp4"
    main(["render", str(root / "run" / "checkpoint.pt"), str(out), "--steps", "4"])
    import imageio.v3 as iio

    frames = iio.imread(out)
    assert frames.shape[0] == 5 and frames.std() > 1  # 4 steps and the first frame, not blank


def test_wandb_logging_runs_offline(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    torch.manual_seed(0)
    out = train_task("direction", "ppo", tmp_path / "run", SMALL, progress=False, wandb=True)
    assert out["frames"] == 128
    assert list((tmp_path / "run" / "wandb").glob("offline-run-*"))


def test_cli_train_reports_the_eval_success(trained, tmp_path, capsys):
    root, _ = trained
    main(["train", "--task", "direction", "--bfm", str(root / "bfm.pt"), "--envs", "2", "--frames", "64",
          "--eval-envs", "2", "--run-dir", str(tmp_path / "run"), "--bfm-log-std", "bfm", "--lr", "1e-3",
          "--critic-lr", "2e-3"])
    out = capsys.readouterr().out
    assert "direction / task_tokens after 64 frames: eval success" in out and "over 4 windows" in out
    assert (tmp_path / "run" / "curves.png").exists()
    saved = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert saved["metadata"]["tasktokens_config"]["bfm_log_std"] is None  # "bfm": the BFM's own sigma
    assert [g["lr"] for g in saved["optimizer"]["param_groups"]] == [1e-3, 2e-3]  # task encoder, critic
    with pytest.raises(SystemExit):
        main(["train", "--task", "direction", "--bfm-log-std", "small"])
    assert "expected a finite log-std or 'bfm', got 'small'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--task", "direction", "--bfm-log-std", "inf"])
    assert "got 'inf'" in capsys.readouterr().err


def test_resuming_refuses_another_runs_checkpoint(trained, tmp_path):
    root, _ = trained
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes((root / "run" / "checkpoint.pt").read_bytes())
    with pytest.raises(ValueError, match=r"belongs to another run \(method: 'task_tokens' there, 'ppo' here\)"):
        train_task("direction", "ppo", run, SMALL, bfm_path=root / "bfm.pt", progress=False)
    with pytest.raises(ValueError, match="seed: 0 there, 1 here"):
        train_task("direction", "task_tokens", run, SMALL, bfm_path=root / "bfm.pt", seed=1, progress=False)
    with pytest.raises(ValueError, match="bfm_log_std: -4.0 there, None here"):
        train_task("direction", "task_tokens", run, replace(SMALL, bfm_log_std=None), bfm_path=root / "bfm.pt",
                   progress=False)
    out = train_task("direction", "ppo", run, SMALL, progress=False, resume=False)  # restart: overwrites
    assert out["frames"] == 128


@pytest.mark.parametrize("method", ["task_tokens", "ppo"])
def test_a_format_0_checkpoint_without_bfm_log_std_sampled_with_the_bfms_sigma(tmp_path, method):
    from dataclasses import asdict

    from tasktokens.training.task_tokens import check_resumable

    def metadata(**config):
        fields = {k: v for k, v in asdict(SMALL).items() if k not in ("ppo", "bfm_log_std")}
        return {"task": "direction", "method": method, "seed": 0, "bfm": None, "tasktokens_config": {**fields, **config}}

    torch.save({"metadata": metadata(), "frames": 0}, tmp_path / "old.pt")  # format 0: no bfm_log_std saved
    check_resumable(tmp_path / "old.pt", metadata(bfm_log_std=None))
    if method == "ppo":  # reads no BFM: the setting does not matter
        check_resumable(tmp_path / "old.pt", metadata(bfm_log_std=-4.0))
    else:
        with pytest.raises(ValueError, match="bfm_log_std: None there, -4.0 here"):
            check_resumable(tmp_path / "old.pt", metadata(bfm_log_std=-4.0))


def test_cli_resume_needs_a_checkpoint(tmp_path, cli_fails):
    cli_fails(["train", "--task", "direction", "--resume", "--run-dir", str(tmp_path / "empty")], "has no checkpoint.pt to continue from")
    cli_fails(["train", "--task", "direction", "--resume", "--restart", "--run-dir", str(tmp_path)], "contradict")
