import pytest
import torch

from tasktokens import keys
from tasktokens.envs import make_env
from tasktokens.training.task_eval import evaluate_task


def _zero_policy(td):
    return td.set(keys.ACTION, torch.zeros(td.batch_size[0], 28))


def test_every_closed_window_is_counted_once():
    # Direction: segments of 199 steps, so a 300-step episode closes two windows per env
    env = make_env("direction", 4, seed=0, eval=True)
    result = evaluate_task(_zero_policy, env)
    assert result["windows"] == 8
    assert 0.0 <= result["success_rate"] <= 1.0 and result["task_error"] > 0


def test_fall_rate_is_the_share_of_episodes_with_a_fall():
    # from the standing pose the zero action crouches and falls within 90 steps (tests/envs/test_humanoid.py)
    falling = make_env("direction", 2, seed=0, eval=True, reset_mode="stand")
    assert evaluate_task(_zero_policy, falling, steps=120)["fall_rate"] == 1.0
    assert evaluate_task(_zero_policy, falling, steps=5)["fall_rate"] == 0.0
    never = make_env("direction", 2, seed=0, eval=True, reset_mode="stand", fall_height=0.0)
    assert evaluate_task(_zero_policy, never, steps=120)["fall_rate"] == 0.0


def test_a_seeded_evaluation_repeats_and_matches_a_fresh_env():
    def wobble(td):  # a policy whose result depends on the goals it meets
        goal = td["task", "goal"][:, :1].float()
        return td.set(keys.ACTION, goal.expand(-1, 28).clamp(-1, 1) * 0.3)

    env = make_env("direction", 2, seed=7, eval=True)
    first = evaluate_task(wobble, env, seed=7)
    evaluate_task(wobble, env, steps=30)  # moves the env's generator on
    assert evaluate_task(wobble, env, seed=7) == first
    assert evaluate_task(wobble, make_env("direction", 2, seed=7, eval=True)) == first


def test_restarted_episodes_are_not_counted():
    env = make_env("direction", 2, seed=0, eval=True, max_episode_steps=100)
    result = evaluate_task(_zero_policy, env, steps=300)  # three episodes' time, the first one counts
    assert result["windows"] == 2


def test_episode_windows_close_at_the_end():
    env = make_env("long_jump", 3, seed=0, eval=True)
    result = evaluate_task(_zero_policy, env)
    # one window per env: an episode that ends early (leaving the corridor) is not counted again
    assert result["windows"] == 3 and result["success_rate"] == 0.0  # a collapsed humanoid jumps nowhere


def test_a_policy_without_an_action_is_refused():
    with pytest.raises(ValueError, match="action"):
        evaluate_task(lambda td: td, make_env("direction", 1, eval=True), steps=1)
    with pytest.raises(ValueError, match="must return the TensorDict"):
        evaluate_task(lambda td: torch.zeros(1, 28), make_env("direction", 1, eval=True), steps=1)


def test_per_window_outcomes_carry_the_goal_each_window_was_measured_on():
    result = evaluate_task(_zero_policy, make_env("direction", 4, seed=0, eval=True), per_window=True)
    assert result["window_goals"].shape == (8, 3) and result["window_success"].shape == (8,)
    assert result["window_success"].float().mean().item() == result["success_rate"]
    # every env closes its first segment at step 199: those windows carry the goal drawn at reset
    reset_speed = make_env("direction", 4, seed=0, eval=True).reset()["task", "goal"][:, 2]
    torch.testing.assert_close(result["window_goals"][:4, 2], reset_speed)
    assert not torch.equal(result["window_goals"][4:, 2], reset_speed)  # the second segments' new goals


def test_seeds_are_summarised_as_the_paper_reports_them():
    from tasktokens.training.task_eval import seeds_summary

    one = seeds_summary([{"checkpoint": "a", "success_rate": 0.4, "windows": 256.0}])
    assert one == {"success_rate": 0.4, "windows": 256.0}
    many = seeds_summary([{"success_rate": 0.2}, {"success_rate": 0.6}])
    assert many["success_rate"] == pytest.approx(0.4) and many["success_rate_std"] == pytest.approx(0.2)
    assert len(many["runs"]) == 2


def test_a_checkpoints_kind_is_read_from_its_keys():
    from tasktokens.checkpoints import CheckpointError, checkpoint_kind

    assert checkpoint_kind({"metadata": {"task": "reach"}, "actor": {}}) == "task"
    assert checkpoint_kind({"actor": {}, "metadata": {}}) == "expert"
    assert checkpoint_kind({"format_version": 1, "state_dict": {}}) == "bfm"
    with pytest.raises(CheckpointError, match="none of the kinds"):
        checkpoint_kind({"weights": 1})
