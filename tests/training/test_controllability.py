"""The controllability measurements, on the shipped BFM where a figure is known, and the benchmark
end to end on a tiny BFM."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
import pytest

from tasktokens.modules.bfm import bfm_inputs, content_hash, load_bfm
from tasktokens.training import controllability as ctl

ROOT = Path(__file__).resolve().parents[2]
BENCHMARK = ROOT / "benchmarks" / "bfm_controllability.py"
AUDITED_BFM = ROOT / "pretraining" / "distill" / "student.pt"  # 9792de91


def test_asked_rollout_starts_standing_and_sets_the_ask(tiny_bfm_path):
    bfm = load_bfm(tiny_bfm_path)
    turn = np.array([np.pi / 2, -np.pi / 2])
    rollout = ctl.asked_rollout(bfm, 1.0, turn, num_envs=2, steps=3, starts="stand")
    assert rollout.along.shape == rollout.planar.shape == rollout.heading_error.shape == (3, 2)
    assert rollout.heading_error[0] == pytest.approx(np.pi / 2, abs=0.1)  # the ask is 90 deg off at the start
    assert rollout.fell.shape == (2,)
    with pytest.raises(ValueError, match="starts"):
        ctl.start_library("lying")


def test_the_audited_bfm_keeps_its_authority_and_latent_gain():
    """The audit's figures (bfm-audit.md: 0.095 left vs right, z gain 0.003) on fewer states, on the
    BFM it measured (9792de91, shipped until 2026-12-25 and loadable by path)."""
    bfm = load_bfm(AUDITED_BFM)
    env, td = ctl.walking_states(bfm, 16)
    same = ctl.prompt_authority(bfm, env, td, (1.0, 0.0), (1.0, 0.0))
    left_right = ctl.prompt_authority(bfm, env, td, (1.0, np.pi / 2), (1.0, -np.pi / 2))
    assert same == 0.0 and 0.06 < left_right < 0.13
    assert ctl.latent_gain(bfm, td) < 0.01


def test_the_shipped_bfm_turns_on_its_prompt_where_the_audited_one_did_not():
    """The must-show's authority (3 x PPO's sigma, 0.165) and a latent that moves the action more
    than the audited BFM's, on the same few states."""
    bfm = load_bfm()
    env, td = ctl.walking_states(bfm, 16)
    assert ctl.prompt_authority(bfm, env, td, (1.0, np.pi / 2), (1.0, -np.pi / 2)) >= 0.165
    assert ctl.latent_gain(bfm, td) > 0.01


@pytest.mark.slow
def test_the_benchmark_writes_every_row_for_each_bfm(tiny_bfm_path, tmp_path):
    results = tmp_path / "RESULTS.md"
    done = subprocess.run([sys.executable, str(BENCHMARK), "--bfm", str(tiny_bfm_path), "--bfm", "shipped", "--quick",
                           "--envs", "4", "--survival-envs", "4", "--tracking-steps", "3", "--results", str(results)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    table = [line for line in results.read_text().splitlines() if line.startswith("| ")]
    assert f"shipped ({content_hash(load_bfm())[:8]})" in table[0] and "tiny_bfm.pt" in table[0]
    figures = [line.split(" | ")[0] for line in table[2:]]
    for needed in ("speed asked 3 m/s", "stop:", "turn 90 deg", "sigma exp(-2.9)", "turn left 90 vs right 90",
                   "KL(posterior", "z at the prior's sigma", "tracking full: v2 locomotion", "tracking sparse"):
        assert any(needed in f for f in figures), needed
    assert all(line.count(" | ") == 3 for line in table[2:])  # figure, target, two BFMs


def test_a_prompt_reaches_the_bfms_text_slot_and_its_response_is_measured(tiny_bfm_path):
    from tasktokens.envs import make_env
    from tasktokens.envs.priors import TEXT, TEXT_MASK
    from tasktokens.envs.text import embed
    from tasktokens.training.prompting import prompt_response, with_prompt
    from tasktokens.training.task_tokens import load_eval_policy

    actor, *_ = load_eval_policy(None, "direction", tiny_bfm_path)
    seen = []
    act = with_prompt(lambda td: seen.append(td.clone()) or actor(td), "a person runs forward")
    env = make_env("direction", 2, seed=0, eval=True, priors="jc")
    act(env.reset())
    assert seen[0][TEXT_MASK].all() and torch.equal(seen[0][TEXT][0], embed(["a person runs forward"])[0])
    result = prompt_response(actor, env, "a person stands still", 5)
    assert result["speed"] >= 0 and result["yaw_rate"] >= 0 and 0 <= result["fell"] <= 1
    with pytest.raises(ValueError, match="needs an env with prior inputs"):
        prompt_response(actor, make_env("direction", 2, eval=True), "a person stands still", 5)


def test_token_reach_measures_the_trained_token_against_none_random_and_the_ascent(tiny_bfm_path):
    bfm = load_bfm(tiny_bfm_path)
    _, td = ctl.walking_states(bfm, 4, steps=3)
    inputs = bfm_inputs(td)
    tokens = 0.5 * torch.randn(4, 1, bfm.config.width, generator=torch.Generator().manual_seed(1))
    figures = ctl.token_reach(bfm, inputs, tokens, steps=20)
    assert figures["trained"] > 0 and figures["random"] > 0
    assert figures["token_norm"] == pytest.approx(tokens.norm(dim=-1).mean().item())
    # the ascent starts at the trained token and only climbs; a larger ball reaches at least as far
    assert figures["reach_x3"] >= figures["reach_x1"] >= figures["trained"]
    with pytest.raises(ValueError, match=r"tokens must be \(N, k, d\)"):
        ctl.token_reach(bfm, inputs, tokens[:, 0])


@pytest.mark.slow
def test_the_token_reach_benchmark_runs_on_a_tiny_task_tokens_run(tiny_bfm_path, tmp_path):
    from tasktokens.training.ppo import PPOConfig
    from tasktokens.training.task_tokens import TaskTokensConfig, train_task

    small = TaskTokensConfig(num_envs=2, encoder_hidden=(16,), critic_hidden=(16,), eval_envs=1, eval_steps=10,
                             ppo=PPOConfig(total_frames=64, frames_per_batch=64, minibatch=32, epochs=1))
    train_task("strike", "task_tokens", tmp_path / "run", small, bfm_path=tiny_bfm_path, progress=False)
    results = tmp_path / "RESULTS.md"
    done = subprocess.run([sys.executable, str(BENCHMARK.with_name("token_reach.py")), "--policy",
                           str(tmp_path / "run" / "checkpoint.pt"), "--bfm", str(tiny_bfm_path), "--envs", "2",
                           "--steps", "40", "--results", str(results)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [line for line in results.read_text().splitlines() if line.startswith("| ") and "checkpoint.pt" in line]
    assert rows and all(line.count(" | ") == 8 for line in rows)


def test_token_noise_spread_grows_with_the_tokens_sigma(tiny_bfm_path):
    bfm = load_bfm(tiny_bfm_path)
    _, td = ctl.walking_states(bfm, 4, steps=3)
    inputs = bfm_inputs(td)
    small, tokens = ctl.token_noise(bfm, inputs, 0.01)
    large, _ = ctl.token_noise(bfm, inputs, 10.0, seed=1)
    assert tokens.shape == (4, 1, bfm.config.width) and tokens.std().item() == pytest.approx(0.01, rel=0.3)
    assert 0 < small < large  # two draws of a tiny sigma are nearly the same token; of a large one, not
    with pytest.raises(ValueError, match="sigma must be > 0"):
        ctl.token_noise(bfm, inputs, 0.0)


def test_the_token_noise_benchmark_writes_a_row_per_bfm_and_sigma(tiny_bfm_path, tmp_path):
    results = tmp_path / "RESULTS.md"
    done = subprocess.run([sys.executable, str(BENCHMARK.with_name("token_noise.py")), "--bfm", str(tiny_bfm_path),
                           "--sigma", "0.5", "--sigma", "2", "--envs", "2", "--steps", "5", "--states", "8",
                           "--results", str(results)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [line for line in results.read_text().splitlines() if line.startswith("| ") and "tiny_bfm.pt" in line]
    assert [row.split(" | ")[1] for row in rows] == ["0.5", "2"] and all(row.count(" | ") == 5 for row in rows)
