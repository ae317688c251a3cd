import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv

from tasktokens import keys

from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.tasks.tracking import REF_ACTION
from tasktokens.modules.expert import make_tracking_critic, make_tracking_expert
import tasktokens.training.ppo as ppo_module
from tasktokens.checkpoints import load_checkpoint
from tasktokens.modules.actors import make_critic, make_mlp_actor
from tasktokens.training.ppo import CHECKPOINT_FORMAT, PPOConfig, _episode_stats, read_training_checkpoint, train_ppo


@pytest.fixture()
def tracking_env(motion):
    return make_env("tracking", 4, seed=0, motion=motion)


def test_expert_starts_on_the_reference_action(tracking_env):
    actor = make_tracking_expert(tracking_env, hidden=(16,))
    td = actor(tracking_env.reset())
    torch.testing.assert_close(td["loc"], td[REF_ACTION])
    assert td["action_log_prob"].shape == (4,)


def test_tiny_training_run_checkpoints_and_resumes(tracking_env, tmp_path):
    actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    before = [p.clone() for p in actor.parameters()]
    config = PPOConfig(total_frames=256, frames_per_batch=64, minibatch=32, epochs=2)
    out = train_ppo(tracking_env, actor, critic, config, tmp_path, resume=False, progress=False)
    assert out["frames"] == 256 and (tmp_path / "checkpoint.pt").exists()
    first = out["run_seconds"]
    assert first == pytest.approx(out["seconds"], rel=0.01) and first > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.parameters()))  # it trained
    assert (tmp_path / "ppo" / "scalars").is_dir()  # CSV logs
    actor2, critic2 = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    longer = PPOConfig(total_frames=384, frames_per_batch=64, minibatch=32, epochs=2)
    out = train_ppo(tracking_env, actor2, critic2, longer, tmp_path, resume=True, progress=False)
    assert out["frames"] == 384  # continued from 256, not from 0
    assert out["run_seconds"] == pytest.approx(first + out["seconds"], rel=0.1)  # both sessions count
    assert load_checkpoint(tmp_path / "checkpoint.pt")["seconds"] == pytest.approx(out["run_seconds"], rel=0.2)
    assert tracking_env.base_env.rng.initial_seed() == 256  # re-seeded: not the first episodes again


def test_a_resumed_run_keeps_the_tracking_curriculum(motion, tmp_path):
    env = make_env("tracking", 4, seed=0, motion=motion)
    actor, critic = make_tracking_expert(env, (16,)), make_tracking_critic(env, (16,))
    config = PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1)
    train_ppo(env, actor, critic, config, tmp_path, progress=False)
    learnt = env.base_env.task.failure.copy()
    assert (learnt != 0.5).any()  # episodes ended and moved the per-clip failure rates
    fresh = make_env("tracking", 4, seed=0, motion=motion)  # a new process: rates start at 0.5
    train_ppo(fresh, make_tracking_expert(fresh, (16,)), make_tracking_critic(fresh, (16,)), config, tmp_path,
              progress=False)  # the run is complete: it only resumes
    assert (fresh.base_env.task.failure == learnt).all()
    with pytest.raises(ValueError, match="does not fit this env .*failure rates are of clips.*--restart"):
        other = make_env("tracking", 4, seed=0, motion=MotionLibrary(["walk", "run"]))
        train_ppo(other, make_tracking_expert(other, (16,)), make_tracking_critic(other, (16,)), config, tmp_path,
                  progress=False)


def test_batched_envs_checkpoint_and_resume(motion, tmp_path):
    # SerialEnv forwards unknown attributes to its workers: the env state must not be looked up by getattr
    env = SerialEnv(2, lambda: make_env("tracking", 1, motion=motion))
    actor, critic = make_tracking_expert(env, (16,)), make_tracking_critic(env, (16,))
    train_ppo(env, actor, critic, PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1), tmp_path,
              progress=False)
    out = train_ppo(env, actor, critic, PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1),
                    tmp_path, progress=False)
    assert out["frames"] == 128


def test_a_resumed_run_takes_the_new_learning_rate(tracking_env, tmp_path):
    def run(lr: float, frames: int) -> dict:
        actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
        config = PPOConfig(total_frames=frames, frames_per_batch=64, minibatch=32, epochs=1, lr=lr)
        train_ppo(tracking_env, actor, critic, config, tmp_path, progress=False)
        return torch.load(tmp_path / "checkpoint.pt", weights_only=False)

    assert run(1e-3, 64)["optimizer"]["param_groups"][0]["lr"] == 1e-3
    resumed = run(1e-5, 128)
    assert resumed["frames"] == 128 and resumed["optimizer"]["param_groups"][0]["lr"] == 1e-5


def test_a_failing_run_keeps_its_last_good_checkpoint(tracking_env, tmp_path):
    actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    train_ppo(tracking_env, actor, critic, PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1),
              tmp_path, progress=False)
    good = (tmp_path / "checkpoint.pt").read_bytes()

    def broken_eval():
        raise RuntimeError("evaluation failed")

    with pytest.raises(RuntimeError, match="evaluation failed"):
        train_ppo(tracking_env, actor, critic, PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32,
                                                         epochs=1), tmp_path, progress=False, evaluate=broken_eval)
    assert (tmp_path / "checkpoint.pt").read_bytes() == good


def test_a_batch_that_the_envs_do_not_divide_is_refused(tracking_env, tmp_path):
    actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    with pytest.raises(ValueError, match="multiple of the env count"):
        train_ppo(tracking_env, actor, critic, PPOConfig(frames_per_batch=66, minibatch=32), tmp_path)


def test_a_checkpoint_of_other_networks_is_refused(tracking_env, tmp_path):
    actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    config = PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1)
    train_ppo(tracking_env, actor, critic, config, tmp_path, progress=False)
    wider = make_tracking_expert(tracking_env, (32,)), make_tracking_critic(tracking_env, (32,))
    with pytest.raises(ValueError, match="does not fit these networks"):
        train_ppo(tracking_env, *wider, config, tmp_path, progress=False)


def test_config_is_checked():
    with pytest.raises(ValueError, match="minibatch"):
        PPOConfig(frames_per_batch=64, minibatch=128)
    with pytest.raises(ValueError, match="epochs"):
        PPOConfig(epochs=0)
    for bad in ({"lr": 0.0}, {"lr": float("nan")}, {"critic_lr": -1e-4}):
        with pytest.raises(ValueError, match="positive, finite learning rate"):
            PPOConfig(**bad)


@pytest.mark.slow
def test_a_killed_run_keeps_its_checkpoint(tmp_path):
    """SIGTERM (what kill and the end of a session send) still writes a last checkpoint."""
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "tasktokens.cli", "pretrain-expert", "--run-dir", str(run), "--frames", "10000000",
           "--envs", "4", "--horizon", "16", "--minibatch", "32", "--hidden", "16", "--threads", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not (run / "ppo" / "scalars").is_dir() or not any((run / "ppo" / "scalars").iterdir()):
            assert time.time() < deadline and proc.poll() is None, "training never logged a batch"
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    record = torch.load(run / "checkpoint.pt", weights_only=False)
    assert record["frames"] >= 64


def test_task_token_checkpoints_are_slim_and_tied_to_their_bfm(motion, tmp_path):
    from tasktokens.modules.actors import make_critic, make_task_token_actor
    from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
    from tasktokens.objectives import make_ppo_loss

    tiny = BFMConfig.tiny()
    env = make_env("direction", 4, seed=0, motion=motion)

    def parts(seed):
        torch.manual_seed(seed)
        bfm = BehaviorFoundationModel(tiny).freeze()
        actor, critic = make_task_token_actor(env, bfm, hidden=(16,)), make_critic(env, hidden=(16,))
        return actor, critic, make_ppo_loss(actor, critic)

    actor, critic, loss = parts(0)
    config = PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1)
    train_ppo(env, actor, critic, config, tmp_path, resume=False, progress=False, loss=loss)
    record = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert not any("bfm" in k for k in record["actor"]) and len(record["bfm_hashes"]) == 1
    actor2, critic2, loss2 = parts(0)  # the same BFM: resumes
    longer = PPOConfig(total_frames=192, frames_per_batch=64, minibatch=32, epochs=1)
    assert train_ppo(env, actor2, critic2, longer, tmp_path, progress=False, loss=loss2)["frames"] == 192
    actor3, critic3, loss3 = parts(1)  # another BFM: refused
    with pytest.raises(ValueError, match="trained against BFM"):
        train_ppo(env, actor3, critic3, longer, tmp_path, progress=False, loss=loss3)


def test_cli_expert_on_a_subset_of_clips(tmp_path, capsys, cli_fails):
    from tasktokens.cli import main

    main(["pretrain-expert", "--run-dir", str(tmp_path), "--clips", "walk", "--frames", "64", "--envs", "4",
          "--horizon", "16", "--minibatch", "32", "--hidden", "16", "--threads", "1"])
    assert "'frames': 64" in capsys.readouterr().out
    record = load_checkpoint(tmp_path / "checkpoint.pt")
    assert record["metadata"]["expert_hidden"] == [16]  # the checkpoint says its architecture
    main(["eval-tracking", str(tmp_path / "checkpoint.pt"), "--steps", "2"])  # so no --expert-hidden is needed
    assert "== expert:" in capsys.readouterr().out
    cli_fails(["eval-tracking", str(tmp_path / "checkpoint.pt"), "--latent", "posterior"], "a stage-1 expert has no latent")
    cli_fails(["pretrain-expert", "--run-dir", str(tmp_path / "b"), "--clips", "moonwalk", "--frames", "64"], "unknown clips.*moonwalk.*available.*walk")


def test_cli_expert_warm_starts_and_holds_a_fixed_sigma(tmp_path, capsys, cli_fails):
    """--init starts a new expert from another's weights; --fixed-log-std holds its sigma there (not
    the learned one it loaded, and no Adam step moves it); a resume with another sigma is refused."""
    from tasktokens.cli import main

    tiny = ["--clips", "walk", "--envs", "4", "--horizon", "16", "--minibatch", "32", "--hidden", "16", "--threads", "1"]
    main(["pretrain-expert", "--run-dir", str(tmp_path / "a"), "--frames", "64", *tiny])
    learned = load_checkpoint(tmp_path / "a" / "checkpoint.pt")["actor"]
    log_std_key = next(k for k in learned if k.endswith("log_std"))
    assert not torch.allclose(learned[log_std_key], torch.full_like(learned[log_std_key], -2.9))  # it was learned
    main(["pretrain-expert", "--run-dir", str(tmp_path / "b"), "--frames", "128", "--init",
          str(tmp_path / "a" / "checkpoint.pt"), "--fixed-log-std", "-2.5", *tiny])
    assert "warm start from" in capsys.readouterr().out
    record = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert record["metadata"]["expert_fixed_log_std"] == -2.5
    torch.testing.assert_close(record["actor"][log_std_key], torch.full_like(learned[log_std_key], -2.5))
    net = [k for k in learned if k.endswith("net.0.weight")]
    step = (record["actor"][net[0]] - learned[net[0]]).abs().max()
    assert 0 < step < 0.01  # trained on from the init: 16 Adam steps at lr 1e-4 away from it
    cli_fails(["pretrain-expert", "--run-dir", str(tmp_path / "b"), "--frames", "192", *tiny],
              "trained with --fixed-log-std -2.5")
    main(["export-policy", str(tmp_path / "a" / "checkpoint.pt"), str(tmp_path / "a_policy.pt")])
    main(["pretrain-expert", "--run-dir", str(tmp_path / "c"), "--frames", "64", "--init",
          str(tmp_path / "a_policy.pt"), "--resync", *tiny])  # from a policy export: its actor, a fresh critic
    assert "the critic starts fresh" in capsys.readouterr().out
    assert load_checkpoint(tmp_path / "c" / "checkpoint.pt")["metadata"]["expert_resync"] is True


def test_cli_expert_records_its_actuation_and_every_loader_keeps_to_it(tmp_path, capsys, cli_fails):
    """--actuation amp: the checkpoint names it; eval-tracking builds its env from it; resuming or
    warm-starting on another actuation, or loading the expert into another's env, is refused."""
    from tasktokens.cli import main
    from tasktokens.modules.expert import load_tracking_expert

    tiny = ["--clips", "walk", "--envs", "4", "--horizon", "16", "--minibatch", "32", "--hidden", "16", "--threads", "1"]
    main(["pretrain-expert", "--run-dir", str(tmp_path / "a"), "--frames", "64", "--actuation", "amp", *tiny])
    checkpoint = tmp_path / "a" / "checkpoint.pt"
    assert load_checkpoint(checkpoint)["metadata"]["actuation"] == "amp"
    main(["eval-tracking", str(checkpoint), "--steps", "2"])
    assert "== expert:" in capsys.readouterr().out
    cli_fails(["pretrain-expert", "--run-dir", str(tmp_path / "a"), "--frames", "128", *tiny],
              "trained on the 'amp' actuation; this env has 'deepmimic'")
    cli_fails(["pretrain-expert", "--run-dir", str(tmp_path / "b"), "--frames", "64", "--init", str(checkpoint), *tiny],
              "trained on the 'amp' actuation")
    with pytest.raises(ValueError, match="trained on the 'amp' actuation"):
        load_tracking_expert(checkpoint, make_env("tracking", 1))
    main(["pretrain-expert", "--run-dir", str(tmp_path / "a"), "--frames", "128", "--actuation", "amp", *tiny])
    assert "'frames': 128" in capsys.readouterr().out


def test_the_default_loss_is_the_configs(tmp_path, monkeypatch):
    """One source of the loss settings: train_ppo without a loss builds make_ppo_loss from the config."""
    from tasktokens.objectives.ppo import TaskTokensPPOLoss

    env = make_env("direction", 2, seed=0)
    actor, critic = make_mlp_actor(env, (16,)), make_critic(env, (16,))
    seen = {}
    real = ppo_module.ppo_update

    def spy(data, gae, loss, *rest):
        seen["loss"] = loss
        return real(data, gae, loss, *rest)

    monkeypatch.setattr(ppo_module, "ppo_update", spy)
    config = PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1, clip_epsilon=0.3,
                       critic_coeff=0.7, clip_value=None, bounds_coeff=0.0)
    train_ppo(env, actor, critic, config, tmp_path, progress=False)
    loss = seen["loss"]
    assert isinstance(loss, TaskTokensPPOLoss) and loss.bounds_coeff == 0.0 and loss.clip_value is None
    assert float(loss.clip_epsilon) == pytest.approx(0.3) and float(loss.critic_coeff) == pytest.approx(0.7)


def test_episode_stats_give_the_fall_share_of_the_finished_episodes():
    flag = lambda *v: torch.tensor(v).unsqueeze(-1)  # noqa: E731
    nxt = TensorDict({keys.DONE: flag(True, True, False, True), keys.FALLEN: flag(True, False, True, False),
                      keys.REWARD: torch.zeros(4, 1), keys.EPISODE_REWARD: torch.ones(4, 1),
                      keys.STEP_COUNT: torch.ones(4, 1, dtype=torch.int64),
                      keys.SUCCESS: flag(False, False, False, False), keys.SUCCESS_VALID: flag(False, False, False, False)},
                     batch_size=[4])
    assert _episode_stats(TensorDict(next=nxt, batch_size=[4]))["episode_fall"] == pytest.approx(1 / 3)
    del nxt[keys.FALLEN]  # an env without the flag: no figure rather than a wrong one
    assert "episode_fall" not in _episode_stats(TensorDict(next=nxt, batch_size=[4]))


def test_checkpoints_say_their_format_and_a_newer_one_is_refused(tracking_env, tmp_path):
    actor, critic = make_tracking_expert(tracking_env, (16,)), make_tracking_critic(tracking_env, (16,))
    train_ppo(tracking_env, actor, critic, PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1),
              tmp_path, progress=False)
    record = load_checkpoint(tmp_path / "checkpoint.pt")
    assert record["format"] == CHECKPOINT_FORMAT and record["env"] is not None
    assert record["seconds"] > 0
    old = {k: v for k, v in record.items() if k not in ("format", "env", "seconds")}  # format 0, as committed before
    torch.save(old, tmp_path / "old.pt")
    upgraded = read_training_checkpoint(tmp_path / "old.pt")
    assert upgraded["format"] == CHECKPOINT_FORMAT and upgraded["env"] is None and upgraded["seconds"] is None
    torch.save({**old, "format": 1, "env": record["env"]}, tmp_path / "one.pt")  # format 1: no training time
    assert read_training_checkpoint(tmp_path / "one.pt")["seconds"] is None
    torch.save({**record, "format": CHECKPOINT_FORMAT + 1}, tmp_path / "new.pt")
    with pytest.raises(ValueError, match=f"new.pt is a checkpoint of format {CHECKPOINT_FORMAT + 1}.*upgrade tasktokens"):
        read_training_checkpoint(tmp_path / "new.pt")


def test_the_committed_reference_checkpoints_read_in_this_format():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for path in ("reference_runs/direction/task_tokens/checkpoint.pt", "reference_runs/direction/ppo/checkpoint.pt"):
        record = read_training_checkpoint(root / path)
        assert record["format"] == CHECKPOINT_FORMAT
        assert "bfm_log_std" in record["metadata"]["tasktokens_config"]
