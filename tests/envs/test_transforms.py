import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tasktokens import keys
from tasktokens.envs import HumanoidEnv, make_env
from tasktokens.envs.transforms import FrictionPerturbation, GravityPerturbation, MassPerturbation


@pytest.mark.parametrize("cls", [FrictionPerturbation, GravityPerturbation, MassPerturbation])
@pytest.mark.parametrize("value", [-0.1, (1.2, 0.8), math.nan, (0.5, math.inf), (1.0, 2.0, 3.0)])
def test_invalid_values_are_refused(cls, value):
    with pytest.raises(ValueError):
        cls(value)


def test_zero_mass_is_refused_but_zero_friction_is_allowed():
    with pytest.raises(ValueError, match="mass scale must be > 0"):
        MassPerturbation(0.0)
    FrictionPerturbation(0.0)


def test_needs_a_humanoid_env():
    from torchrl.envs import GymEnv

    env = GymEnv("Pendulum-v1").append_transform(FrictionPerturbation(0.5))
    with pytest.raises(TypeError, match="HumanoidEnv"):
        env.reset()


def test_ranges_are_drawn_per_env_and_only_at_their_reset(motion):
    env = make_env("upright", 8, seed=0, motion=motion)
    env = env.append_transform(FrictionPerturbation((0.4, 1.2))).append_transform(MassPerturbation((0.5, 2.0)))
    td = env.reset()
    friction = td[keys.FRICTION].squeeze(-1)
    assert ((friction >= 0.4) & (friction <= 1.2)).all() and len(friction.unique()) == 8
    base = env.base_env
    geom_friction = base.sim.batch.expanded("geom_friction")
    np.testing.assert_allclose(geom_friction[:, 0, 0], friction.numpy(), rtol=1e-6)  # the floor
    body_mass = base.sim.batch.expanded("body_mass")
    np.testing.assert_allclose(body_mass[:, 1:].sum(1), 45.0 * td[keys.MASS].squeeze(-1).numpy(), rtol=1e-5)

    mask = torch.zeros(8, 1, dtype=torch.bool)
    mask[5] = True
    after = env.reset(TensorDict({keys.RESET: mask}, batch_size=[8]))
    changed = base.physics.friction.astype(np.float32) != friction.numpy()
    assert changed.tolist() == [False] * 5 + [True] + [False] * 2
    assert after[keys.FRICTION][5].item() == np.float32(base.physics.friction[5])


def test_fixed_values_and_reproducible_draws(motion):
    env = make_env("upright", 4, seed=1, motion=motion).append_transform(GravityPerturbation(1.5))
    td = env.reset()
    torch.testing.assert_close(td[keys.GRAVITY], torch.tensor([[0.0, 0.0, -9.81 * 1.5]]).expand(4, 3))

    def draws(seed):
        e = make_env("upright", 4, seed=seed, motion=motion).append_transform(MassPerturbation((0.5, 2.0)))
        return e.reset()[keys.MASS]

    torch.testing.assert_close(draws(7), draws(7))
    assert not torch.equal(draws(7), draws(8))


def _step_zero(env, td, n):
    for _ in range(n):
        td = env.step(td.set(keys.ACTION, torch.zeros(env.num_envs, 28)))["next"]
    return td


def test_higher_gravity_falls_faster():
    """Dropped from 1 m above its standing height, the humanoid falls ~1.5x farther in 0.2 s."""
    env = HumanoidEnv(num_envs=2, random_heading=False, fall_height=0.0, seed=0).append_transform(
        GravityPerturbation((1.0, 1.0))
    )
    td = env.reset()
    base = env.base_env
    base.physics.set_gravity_scale(torch.tensor([1]), torch.tensor([1.5]))
    qpos = np.tile(base.model.qpos0, (2, 1))
    qpos[:, 2] += 1.0
    base.set_state(torch.arange(2), qpos, np.zeros((2, 34)))
    _step_zero(env, td, 6)
    drop = 1.0 + base.model.qpos0[2] - base.sim.qpos[:, 2]
    assert drop[0] == pytest.approx(0.5 * 9.81 * 0.2**2, rel=0.25)
    assert 1.3 < drop[1] / drop[0] < 1.7


def test_low_friction_makes_a_pushed_humanoid_slide():
    """Lying on the floor and pushed at 2 m/s, it stops within cm at x1.0 and slides >1 m at x0.1."""
    env = HumanoidEnv(num_envs=2, random_heading=False, fall_height=0.0, seed=0)
    td = env.reset()
    env.physics.set_friction(torch.arange(2), torch.tensor([1.0, 0.1]))
    qpos = np.tile(env.model.qpos0, (2, 1))
    qpos[:, 2] = 0.12
    qpos[:, 3:7] = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]  # on its back
    qvel = np.zeros((2, 34))
    qvel[:, 0] = 2.0
    env.set_state(torch.arange(2), qpos, qvel)
    _step_zero(env, td, 30)
    slide = env.sim.qpos[:, 0]
    assert slide[0] < 0.15 and slide[1] > 1.0
