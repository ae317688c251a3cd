import json
import pytest
import torch

from tasktokens.envs import make_env
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, bfm_inputs, load_bfm, save_bfm
from tasktokens.modules.expert import make_tracking_expert
from tasktokens.objectives.distillation import DistillationLoss, kl_coefficient, kl_residual
from tasktokens.training.distill import DistillConfig, distill, rollout_action, student_mean, unmasked_future

TINY = BFMConfig.tiny()


def test_kl_is_zero_for_a_residual_of_nothing_and_grows_with_it():
    mu, logvar = torch.zeros(4, 8), torch.zeros(4, 8)
    assert (kl_residual(mu, logvar, mu, logvar) == 0).all()
    assert (kl_residual(mu, logvar, mu + 1, logvar) > 0).all()
    assert kl_coefficient(0, 100) == 1e-4 and kl_coefficient(100, 100) == 1e-2 and kl_coefficient(500, 100) == 1e-2


def test_tiny_distillation_runs_learns_and_resumes(motion, tmp_path):
    env = make_env("tracking", 4, seed=0, priors="jc+text", motion=motion)
    expert = make_tracking_expert(env, hidden=(16,))
    torch.manual_seed(0)
    student = BehaviorFoundationModel(TINY)
    config = DistillConfig(total_frames=256, steps_per_iteration=16, epochs=3, minibatch=32)
    out = distill(env, expert, student, config, tmp_path, resume=False, progress=False)
    assert out["frames"] == 256 and out["mse"] > 0
    saved = load_bfm(tmp_path / "student.pt")
    assert saved.metrics["frames"] == 256
    resumed = BehaviorFoundationModel(TINY)
    # the resumed run anneals: its last iteration (frames 320-384) trains at a quarter of the rate
    out = distill(env, expert, resumed, DistillConfig(total_frames=384, steps_per_iteration=16, epochs=1,
                                                      minibatch=32, lr_decay_frames=256), tmp_path,
                  resume=True, progress=False)
    assert out["frames"] == 384 and out["lr"] == pytest.approx(2e-4 * 64 / 256)
    assert env.base_env.rng.initial_seed() == 256  # re-seeded on resume: not the first episodes again
    fresh = make_env("tracking", 4, seed=0, priors="jc+text", motion=motion)  # as in a new process
    distill(fresh, expert, BehaviorFoundationModel(TINY), DistillConfig(total_frames=384), tmp_path, progress=False)
    assert (env.base_env.task.failure != 0.5).any()  # episodes ended and moved the failure rates
    assert (fresh.base_env.task.failure == env.base_env.task.failure).all()  # the tracking curriculum came back
    other = BehaviorFoundationModel(BFMConfig(width=8, layers=1, heads=2, ffn=16, token_hidden=(8,)))
    with pytest.raises(ValueError, match="BFM of another size"):
        distill(env, expert, other, config, tmp_path, resume=True, progress=False)


def test_expert_warmup_share_falls_linearly_to_zero():
    config = DistillConfig(expert_warmup_frames=1000)
    assert [config.expert_share(f) for f in (0, 500, 1000, 5000)] == [1.0, 0.5, 0.0, 0.0]
    assert DistillConfig(expert_warmup_frames=0).expert_share(0) == 0.0
    with pytest.raises(ValueError, match="expert_warmup_frames"):
        DistillConfig(expert_warmup_frames=-1)


def test_rollout_action_mixes_the_expert_in_then_adds_the_rollout_noise():
    student, label = torch.zeros(20_000, 4), torch.full((20_000, 4), 0.5)
    generator = torch.Generator().manual_seed(0)
    warm = DistillConfig(expert_warmup_frames=1000)
    assert torch.equal(rollout_action(student, label, warm, 1000, generator), student)  # the mean, past warm-up
    assert rollout_action(student, label, warm, 500, generator)[:, 0].mean() == pytest.approx(0.25, abs=0.01)
    noisy = rollout_action(student, label, DistillConfig(rollout_log_std=-2.0), 10**9, generator)
    assert noisy.mean().abs() < 0.01 and noisy.std() == pytest.approx(torch.tensor(-2.0).exp().item(), rel=0.02)
    assert rollout_action(student + 0.99, label, DistillConfig(rollout_log_std=0.0), 10**9, generator).max() == 1.0
    with pytest.raises(ValueError, match="rollout_log_std"):
        DistillConfig(rollout_log_std=float("nan"))
    for bad in ({"leash": 0.0}, {"leash": float("inf")}, {"drift": -1.0}, {"ask_speed_cap": 0.0}):
        with pytest.raises(ValueError, match=f"{next(iter(bad))} must be a finite number > 0"):
            DistillConfig(**bad)


def test_lr_is_constant_then_falls_linearly_to_zero_at_the_end():
    config = DistillConfig(total_frames=1000, lr=1e-3, lr_decay_frames=400)
    assert [config.lr_at(f) for f in (0, 600, 800, 1000, 1200)] == pytest.approx([1e-3, 1e-3, 5e-4, 0.0, 0.0])
    assert DistillConfig(lr=1e-3).lr_at(10**9) == 1e-3
    with pytest.raises(ValueError, match="lr_decay_frames"):
        DistillConfig(lr_decay_frames=-1)


def test_each_clip_is_labelled_by_its_assigned_expert(motion):
    import numpy as np

    from tasktokens.modules.expert import ExpertPerClip

    env = make_env("tracking", 3, seed=0, motion=motion)
    task = env.base_env.task
    kick = motion.clip_index("kick")
    task.schedule = (np.array([motion.clip_index("walk"), kick, kick]), np.zeros(3))
    td = env.reset()
    experts = [make_tracking_expert(env, hidden=(16,)) for _ in range(2)]
    torch.nn.init.constant_(experts[1].module[0].module.net[-1].bias, 0.5)  # expert 1 adds 0.5 everywhere
    assignment = torch.zeros(motion.num_clips, dtype=torch.long)
    assignment[kick] = 1
    labels = ExpertPerClip(experts, assignment)(td.clone()).get("loc")
    ref = td["task", "ref_action"]
    torch.testing.assert_close(labels[0], ref[0])  # the walk: expert 0, the reference action itself
    torch.testing.assert_close(labels[1:], ref[1:] + 0.5)
    with pytest.raises(ValueError, match="assignment"):
        ExpertPerClip(experts, torch.full((motion.num_clips,), 2))


def test_cli_a_missing_expert_is_refused_by_name_before_anything_is_built(tmp_path, cli_fails):
    """The expert is read first (it names the actuation the env is built with); an unknown
    --specialist clip is refused too, in test_cli_distills_on_a_subset_of_clips."""
    cli_fails(["pretrain-distill", "--expert", str(tmp_path / "x.pt"), "--specialist", "moonwalk=x.pt",
              "--run-dir", str(tmp_path)], "no checkpoint at .*x.pt")


def test_cli_rollout_log_std_must_be_finite(tmp_path, capsys):
    from tasktokens.cli import main

    with pytest.raises(SystemExit):
        main(["pretrain-distill", "--rollout-log-std", "nan", "--run-dir", str(tmp_path)])
    assert "expected a finite log-std, got 'nan'" in capsys.readouterr().err


def test_rollout_noise_ramps_in_from_its_start():
    config = DistillConfig(rollout_log_std=-2.0, noise_ramp_start=1000, noise_ramp_frames=400)
    full = torch.tensor(-2.0).exp().item()
    assert [config.noise_std(f) for f in (0, 999, 1000, 1200, 1400, 10**9)] == pytest.approx(
        [0.0, 0.0, 0.0, full / 2, full, full])
    assert DistillConfig().noise_std(10**9) == 0.0  # no rollout noise: none ever
    assert DistillConfig(rollout_log_std=-2.0).noise_std(0) == pytest.approx(full)  # no ramp: all at once
    with pytest.raises(ValueError, match="noise_ramp_frames"):
        DistillConfig(noise_ramp_frames=-1)


def _loss_case(n: int = 8):
    torch.manual_seed(0)
    student = BehaviorFoundationModel(TINY).eval()  # its input normalisers fixed: every call sees the same inputs
    td = make_env("tracking", n, seed=0, priors="jc+text").reset()
    return student, DistillationLoss(student), bfm_inputs(td), unmasked_future(td), torch.zeros(n, TINY.action_size)


def test_kl_below_the_free_nats_floor_is_not_penalised_sample_by_sample():
    student, loss_fn, inputs, future, label = _loss_case()
    with torch.no_grad():
        per_sample = kl_residual(*student.prior(*student.tokens(**inputs)), *student.posterior_residual(inputs["observation"], future))
    torch.manual_seed(1)
    plain = loss_fn(inputs, future, label, beta=1.0)
    assert plain["kl"].item() == pytest.approx(per_sample.mean().item())
    above_all = per_sample.max().item() + 1.0
    torch.manual_seed(1)
    floored = loss_fn(inputs, future, label, beta=1.0, free_nats=above_all)
    assert plain["kl"] > 0 and floored["kl"] == plain["kl"]
    assert (floored["loss"] - floored["mse"]).item() == pytest.approx(above_all)  # the floor, a constant

    def grads(beta: float, free_nats: float) -> list[torch.Tensor]:
        student.zero_grad()
        torch.manual_seed(1)
        loss_fn(inputs, future, label, beta=beta, free_nats=free_nats)["loss"].backward()
        return [p.grad.clone() for p in student.posterior.parameters()]

    for with_floor, without_kl in zip(grads(1.0, above_all), grads(0.0, 0.0)):  # under the floor: no KL pull
        assert torch.allclose(with_floor, without_kl)
    above_the_mean = 0.5 * (per_sample.mean() + per_sample.max()).item()  # the batch's mean is under it, one sample is not
    assert any(not torch.allclose(a, b) for a, b in zip(grads(1.0, above_the_mean), grads(0.0, 0.0)))
    with pytest.raises(ValueError, match="kl_free_nats"):
        DistillConfig(kl_free_nats=-1.0)


def test_the_prior_weight_adds_the_mse_of_the_action_inference_takes():
    student, loss_fn, inputs, future, label = _loss_case()
    label = label + 0.1
    torch.manual_seed(1)
    plain = loss_fn(inputs, future, label, beta=1e-2)
    torch.manual_seed(1)
    weighted = loss_fn(inputs, future, label, beta=1e-2, prior_weight=0.5)
    with torch.no_grad():
        inference = (student.eval()(**inputs) - label).pow(2).mean()
    assert "prior_mse" not in plain and weighted["prior_mse"].item() == pytest.approx(inference.item(), rel=1e-5)
    assert (weighted["loss"] - plain["loss"]).item() == pytest.approx(0.5 * inference.item(), rel=1e-5)
    with pytest.raises(ValueError, match="prior_weight"):
        DistillConfig(prior_weight=-0.5)


def test_posterior_rollouts_read_the_episode_noise_and_prior_rollouts_do_not():
    torch.manual_seed(0)
    student = BehaviorFoundationModel(TINY)
    env = make_env("tracking", 4, seed=0, priors="jc+text")
    td = env.reset()
    inputs, future = bfm_inputs(td), unmasked_future(td)
    zero, one = torch.zeros(4, TINY.latent), torch.ones(4, TINY.latent)
    with torch.no_grad():
        assert torch.equal(student_mean(student, inputs, future, zero, "prior"), student(**inputs))
        assert not torch.allclose(student_mean(student, inputs, future, zero, "posterior"),
                                  student_mean(student, inputs, future, one, "posterior"))
    with pytest.raises(ValueError, match="rollout_latent"):
        DistillConfig(rollout_latent="mean")


def test_a_specialist_labels_every_clip_of_its_list_and_their_mirrors(motion, tmp_path):
    from tasktokens.modules.expert import ExpertPerClip, make_labeller

    env = make_env("tracking", 2, seed=0, motion=motion)
    for name in ("expert", "specialist"):
        torch.save({"actor": make_tracking_expert(env, hidden=(16,)).state_dict()}, tmp_path / f"{name}.pt")
    labeller = make_labeller(env, tmp_path / "expert.pt", [(["kick", "punch"], tmp_path / "specialist.pt")], (16,))
    assert isinstance(labeller, ExpertPerClip) and len(labeller.experts) == 2  # the specialist loaded once
    chosen = {motion.names[i] for i in torch.nonzero(labeller.assignment == 1).flatten().tolist()}
    assert chosen == {"kick", "kick_mirror", "punch", "punch_mirror"}
    with pytest.raises(ValueError, match="takes clips of"):
        make_labeller(env, tmp_path / "expert.pt", [(["kick", "moonwalk"], tmp_path / "specialist.pt")], (16,))


def test_a_noise_ramp_needs_a_noise_and_free_nats_are_checked_when_read(tmp_path, cli_fails):
    with pytest.raises(ValueError, match="give rollout_log_std too"):
        DistillConfig(noise_ramp_frames=1000)
    cli_fails(["pretrain-distill", "--kl-free-nats", "nan", "--run-dir", str(tmp_path)],
              "argument --kl-free-nats: expected a finite number >= 0")
    cli_fails(["pretrain-distill", "--prior-action-weight", "-1", "--run-dir", str(tmp_path)],
              "argument --prior-action-weight: expected a finite number >= 0")


def test_cli_distills_on_a_subset_of_clips(tmp_path, cli_fails):
    from tasktokens.cli import main

    expert = tmp_path / "expert"
    main(["pretrain-expert", "--run-dir", str(expert), "--clips", "walk", "--frames", "64", "--envs", "4",
          "--horizon", "16", "--minibatch", "32", "--hidden", "16", "--threads", "1"])
    flags = ["--expert", str(expert / "checkpoint.pt"), "--frames", "64", "--envs", "4", "--horizon", "16",
             "--minibatch", "32", "--threads", "1"]
    main(["pretrain-distill", "--run-dir", str(tmp_path / "student"), "--clips", "walk", "turn_left0", *flags])
    assert load_bfm(tmp_path / "student" / "student.pt").metrics["frames"] == 64
    init = load_bfm(tmp_path / "student" / "student.pt")
    main(["pretrain-distill", "--run-dir", str(tmp_path / "warm"), "--clips", "walk", *flags, "--seed", "1",
          "--init", str(tmp_path / "student" / "student.pt")])
    main(["pretrain-distill", "--run-dir", str(tmp_path / "cold"), "--clips", "walk", *flags, "--seed", "1",
          "--jc-pattern", "0.5", "--prior-action-weight", "0.5", "--walk-prompts", "0.25", "--leash", "0.1", "--drift", "1",
          "--resync", "--ask-prompts", "0.5", "--ask-speed-cap", "2"])
    config = json.loads((tmp_path / "cold" / "distill_config.json").read_text())
    assert config["jc_pattern"] == 0.5 and config["prior_weight"] == 0.5 and config["walk_prompts"] == 0.25
    assert config["leash"] == 0.1 and config["drift"] == 1.0 and config["resync"] is True
    assert config["ask_prompts"] == 0.5 and config["ask_speed_cap"] == 2.0
    for scalar in ("prior_mse", "ask_switches"):
        assert (tmp_path / "cold" / "distill" / "scalars" / f"{scalar}.csv").exists()
    gap = lambda run: max((a - b).abs().max().item() for a, b in  # noqa: E731
                          zip(load_bfm(tmp_path / run / "student.pt").parameters(), init.parameters()))
    assert gap("warm") < 0.01 < gap("cold")  # four Adam steps from the init, not a new seed's weights
    cli_fails(["pretrain-distill", "--run-dir", str(tmp_path / "b"), "--clips", "moonwalk", *flags],
              "unknown clips.*moonwalk")
    for flag in ("--jc-pattern", "--walk-prompts"):
        cli_fails(["pretrain-distill", "--run-dir", str(tmp_path / "b"), *flags, flag, "1.5"], "expected a probability")
    for flag in ("--leash", "--drift"):
        cli_fails(["pretrain-distill", "--run-dir", str(tmp_path / "b"), *flags, flag, "0"], "expected a number > 0")
    cli_fails(["pretrain-distill", "--run-dir", str(tmp_path / "c"), "--clips", "walk", *flags,
               "--specialist", f"run={expert / 'checkpoint.pt'}"], "--specialist takes clips of")


def test_a_student_is_distilled_on_its_experts_actuation_and_says_so(tmp_path, cli_fails):
    """An expert of the amp actuation makes its student's rollouts on it and an amp BFM; a warm start
    from a BFM of another actuation is refused."""
    from tasktokens.cli import main

    tiny = ["--envs", "4", "--horizon", "16", "--minibatch", "32", "--threads", "1", "--clips", "walk"]
    main(["pretrain-expert", "--run-dir", str(tmp_path / "expert"), "--frames", "64", "--hidden", "16",
          "--actuation", "amp", *tiny])
    flags = ["--expert", str(tmp_path / "expert" / "checkpoint.pt"), "--frames", "64", *tiny]
    main(["pretrain-distill", "--run-dir", str(tmp_path / "student"), *flags])
    assert load_bfm(tmp_path / "student" / "student.pt").actuation == "amp"
    torch.manual_seed(0)
    save_bfm(BehaviorFoundationModel(BFMConfig()), tmp_path / "default.pt")
    cli_fails(["pretrain-distill", "--run-dir", str(tmp_path / "warm"), *flags, "--init", str(tmp_path / "default.pt")],
              "distilled on the 'deepmimic' actuation, this run's expert on 'amp'")
