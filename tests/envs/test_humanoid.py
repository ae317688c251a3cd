import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tasktokens import keys
from tasktokens.envs import HumanoidEnv, make_env
from tasktokens.envs.motion import lowest_foot_point
from tasktokens.envs.observations import heading, state_observation
from tasktokens.envs.rotations import quat_from_yaw, quat_mul, rotate_z
from tasktokens.envs.transforms import FrictionPerturbation, GravityPerturbation, MassPerturbation

TRANSFORMS = [None, FrictionPerturbation((0.4, 1.2)), GravityPerturbation(1.5), MassPerturbation((0.8, 1.2))]


@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("transform", TRANSFORMS, ids=repr)
def test_check_env_specs(motion, num_envs, transform):
    env = make_env("upright", num_envs, seed=0, motion=motion)
    if transform is not None:
        env = env.append_transform(transform)
    check_env_specs(env, seed=0)


def test_the_amp_actuation_env_passes_the_spec_check_and_scales_actions_its_own_way(motion):
    from tasktokens.assets.humanoid import action_offset_scale

    env = make_env("tracking", 2, seed=0, motion=motion, actuation="amp")
    check_env_specs(env, seed=0)
    base = env.base_env
    assert base.actuation == "amp" and base.model.actuator_gainprm[0, 0] == 600  # AMP's abdomen
    np.testing.assert_allclose(base.action_offset_scale()[1], action_offset_scale(base.model, "amp")[1])
    assert make_env("upright", 1).base_env.actuation == "deepmimic"
    with pytest.raises(ValueError, match="unknown actuation 'stiff'"):
        make_env("upright", 1, actuation="stiff")


def _zeros(env):
    return torch.zeros(env.num_envs, env.model.nu)


def test_observation_layout_and_reset_modes(motion):
    env = HumanoidEnv(num_envs=4, reset_mode="stand", seed=0)
    obs = env.reset()[keys.OBSERVATION]
    assert obs.shape == (4, 223) and obs.dtype == torch.float32
    assert torch.allclose(obs[:, 0], torch.tensor(0.89))  # root height first
    env = HumanoidEnv(num_envs=64, reset_mode="motion", motion=motion, seed=0)
    env.reset()
    assert (env.sim.qpos[:, :2] == 0).all()  # episodes start at the origin
    lowest = lowest_foot_point(env.sim)
    assert lowest.min() > -0.005  # mocap poses that sink into the floor are lifted clear of it


def test_observation_is_heading_and_position_invariant():
    """Turning and moving the whole humanoid on the floor leaves its observation unchanged."""
    env = HumanoidEnv(num_envs=2, random_heading=False, seed=0)
    env.reset()
    qpos = np.tile(env.model.qpos0, (2, 1))
    qpos[:, 7:] = np.random.default_rng(0).uniform(-0.3, 0.3, (1, 28))
    qvel = np.tile(np.random.default_rng(1).normal(size=(1, 34)), (2, 1))
    yaw = torch.tensor(1.1, dtype=torch.float64)
    qpos[1, :2] += [3.0, -2.0]
    qpos[1, 3:7] = quat_mul(quat_from_yaw(yaw), torch.from_numpy(qpos[1, 3:7])).numpy()
    qvel[1, :3] = rotate_z(torch.from_numpy(qvel[1, :3]), yaw).numpy()  # world-frame root velocity
    env.set_state(torch.arange(2), qpos, qvel)
    bodies = env.sim.body_arrays()
    obs = state_observation(bodies, heading(bodies.rot))
    torch.testing.assert_close(obs[0], obs[1], atol=1e-5, rtol=0)


def test_partial_reset_touches_only_the_masked_envs(motion):
    env = HumanoidEnv(num_envs=6, reset_mode="motion", motion=motion, seed=0)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set(keys.ACTION, torch.rand(6, 28) * 2 - 1))["next"]
    before = env.sim.qpos.copy()
    mask = torch.tensor([True, False, False, True, False, False]).unsqueeze(-1)
    env.reset(TensorDict({keys.RESET: mask}, batch_size=[6]))
    after = env.sim.qpos
    assert (after[[1, 2, 4, 5]] == before[[1, 2, 4, 5]]).all()
    assert (after[[0, 3]] != before[[0, 3]]).any(axis=1).all()


def test_seeding_makes_rollouts_reproducible(motion):
    def rollout(seed):
        env = HumanoidEnv(num_envs=4, reset_mode="motion", motion=motion, seed=seed)
        torch.manual_seed(0)
        return env.rollout(20, break_when_any_done=False)["next", keys.OBSERVATION]

    torch.testing.assert_close(rollout(3), rollout(3))
    assert not torch.equal(rollout(3), rollout(4))


def test_falls_terminate():
    env = HumanoidEnv(num_envs=2, seed=0)
    td = env.reset()
    for step in range(90):  # zero action crouches (knee targets mid-range) and falls
        td = env.step(td.set(keys.ACTION, _zeros(env)))
        assert torch.equal(td["next", keys.FALLEN], td["next", keys.TERMINATED])
        if td["next", keys.TERMINATED].all():
            break
        td = td["next"]
    assert td["next", keys.TERMINATED].all() and step < 89
    non_foot = env._non_foot
    assert (env.sim.body_arrays().pos[:, non_foot, 2].min(axis=1) < env.fall_height).all()
    assert not td["next", keys.INVALID_PHYSICS].any()


def test_truncation_by_step_counter(motion):
    env = make_env("upright", 2, seed=0, max_episode_steps=3, reset_mode="stand", fall_height=0.0, motion=motion)
    data = env.rollout(3, lambda td: td.set(keys.ACTION, torch.zeros(2, 28)), break_when_any_done=False)
    assert data["next", keys.TRUNCATED][:, -1].all() and not data["next", keys.TERMINATED].any()


def test_bad_actions_are_handled_and_flagged():
    twin = [HumanoidEnv(num_envs=3, seed=0) for _ in range(2)]
    for env in twin:
        env.reset()
    bad = torch.zeros(3, 28)
    bad[0, 4] = float("nan")
    bad[1, 7] = float("inf")
    bad[2, :] = 1e9
    good = torch.zeros(3, 28)
    good[2, :] = 1.0  # what 1e9 is clipped to
    out_bad = twin[0].step(TensorDict({keys.ACTION: bad}, batch_size=[3]))["next"]
    out_good = twin[1].step(TensorDict({keys.ACTION: good}, batch_size=[3]))["next"]
    assert out_bad[keys.INVALID_ACTION].squeeze(-1).tolist() == [True, True, False]
    assert torch.isfinite(out_bad[keys.OBSERVATION]).all()
    torch.testing.assert_close(out_bad[keys.OBSERVATION], out_good[keys.OBSERVATION])
    with pytest.raises(ValueError, match=r"action must have shape \(3, 28\)"):
        twin[0].step(TensorDict({keys.ACTION: torch.zeros(3, 27)}, batch_size=[3]))


def test_unstable_physics_resets_only_that_env():
    env = HumanoidEnv(num_envs=3, seed=0)
    td = env.reset()
    env.sim.qvel[1] = 1e12  # MuJoCo will flag the state as unstable and reset it
    out = env.step(td.set(keys.ACTION, _zeros(env)))["next"]
    assert out[keys.INVALID_PHYSICS].squeeze(-1).tolist() == [False, True, False]
    assert out[keys.TERMINATED].squeeze(-1).tolist() == [False, True, False]
    assert out[keys.REWARD][1] == 0 and torch.isfinite(out[keys.OBSERVATION]).all()
    assert env.sim.qpos[1, 2] == pytest.approx(0.89)  # back at the standing pose


def test_constructor_refuses_bad_arguments():
    for kwargs, message in (
        ({"num_envs": 0}, "num_envs"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"reset_mode": "teleport"}, "reset_mode"),
        ({"fall_height": math.nan}, "fall_height"),
    ):
        with pytest.raises(ValueError, match=message):
            HumanoidEnv(**kwargs)
    with pytest.raises(ValueError, match="unknown task"):
        make_env("backflip")


@pytest.mark.slow
def test_random_action_soak_has_no_nan(motion):
    """10k steps over 64 envs with random and extreme actions, auto-reset as a collector does."""
    env = make_env("upright", 64, seed=0, motion=motion)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    invalid_physics = 0
    for step in range(10_000):
        action = torch.rand(64, 28, generator=g) * 2 - 1
        if step % 50 == 0:
            action[step % 64] = torch.tensor([float("nan"), float("inf"), -1e9, 1e9] * 7)
        data, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
        assert torch.isfinite(data["next", keys.OBSERVATION]).all(), step
        invalid_physics += int(data["next", keys.INVALID_PHYSICS].sum())
    assert invalid_physics < 64 * 10_000 * 0.01  # blow-ups are rare, and each was recovered


def test_the_physics_threads_follow_torchs_unless_given():
    """A command's --threads sets torch's thread count before the env is built, and with it the
    MuJoCo threads: the two never add up to more than the cores asked for."""
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert make_env("upright", 4, reset_mode="stand").base_env.sim.nthread == 1
        torch.set_num_threads(2)
        assert make_env("upright", 4, reset_mode="stand").base_env.sim.nthread == 2
        assert make_env("upright", 1, reset_mode="stand").base_env.sim.nthread == 1  # at most one per sim
        assert make_env("upright", 4, reset_mode="stand", nthread=3).base_env.sim.nthread == 3
    finally:
        torch.set_num_threads(threads)
