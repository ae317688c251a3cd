"""The tasks as gymnasium environments: registered ids, gymnasium's env checker, and a vector env
that resets a finished sub-env in the same step."""

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
import tasktokens.envs.gymnasium_env  # noqa: E402,F401  (registers the ids)
from tasktokens.names import TRAINABLE_TASKS  # noqa: E402


@pytest.mark.parametrize("gym_id", ["tasktokens/Direction-v0", "tasktokens/Steering-v0", "tasktokens/Reach-v0",
                                    "tasktokens/Strike-v0", "tasktokens/LongJump-v0"])
def test_each_task_passes_gymnasiums_env_checker(gym_id):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(gym_id, disable_env_checker=True)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        check_env(env.unwrapped, skip_render_check=True)
    assert len(TRAINABLE_TASKS) == 5


def test_the_vector_env_is_the_batched_env_and_resets_in_the_same_step():
    envs = gymnasium.make_vec("tasktokens/Direction-v0", num_envs=3, priors="jc", seed=0)
    obs, _ = envs.reset(seed=0)
    assert obs["observation"].shape == (3, 223) and obs["targets"].shape == (3, 11, 114)
    assert envs.observation_space.contains(obs)
    ended = None
    for _ in range(200):  # random actions: the humanoids fall and their episodes end
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (3,) and terminated.dtype == bool
        if (terminated | truncated).any():
            ended = (terminated | truncated, info, obs)
            break
    assert ended is not None
    done, info, obs = ended
    assert (info["_final_obs"] == done).all()
    first = done.argmax()
    assert not np.array_equal(info["final_obs"]["observation"][first], obs["observation"][first])
    envs.close()


def test_both_entry_points_take_the_actuation():
    one = gymnasium.make("tasktokens/Reach-v0", actuation="amp", disable_env_checker=True)
    many = gymnasium.make_vec("tasktokens/Reach-v0", num_envs=2, actuation="amp")
    assert one.unwrapped.batched.env.base_env.actuation == many.batched.env.base_env.actuation == "amp"
    assert gymnasium.make("tasktokens/Reach-v0", disable_env_checker=True).unwrapped.batched.env.base_env.actuation == "deepmimic"
    many.close()
