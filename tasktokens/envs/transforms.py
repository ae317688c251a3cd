"""Out-of-distribution physics as composable torchrl transforms: friction, gravity, body mass.

Each transform takes a fixed scale or a (low, high) range, and at every reset draws a scale for
each env being reset (only those: a partial reset leaves the others' physics untouched) from the
env's own generator, so `env.set_seed` makes the perturbations reproducible too. The values are
applied before the base env resets, so the new episode starts under the new physics, and the env
echoes them under ("physics", ...).

    env = make_env("upright", num_envs=64).append_transform(FrictionPerturbation(0.4))
    env = env.append_transform(GravityPerturbation((1.0, 1.5)))
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform

from tasktokens.envs.humanoid import HumanoidEnv
from tasktokens.envs.physics import PhysicsParams

Scale = float | tuple[float, float]


def _parse_scale(name: str, value: Scale, minimum: float, strict: bool) -> tuple[float, float]:
    """A fixed scale or a (low, high) range, checked: finite, above the minimum, low <= high."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise ValueError(f"{name} range must be (low, high), got {value!r}")
        low, high = (float(v) for v in value)
    else:
        low = high = float(value)
    for v in (low, high):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {value!r}")
        if v < minimum or (strict and v == minimum):
            raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum}, got {value!r}")
    if low > high:
        raise ValueError(f"{name} range has low > high: {value!r}")
    return low, high


class PhysicsPerturbation(Transform):
    """Base class: draws one scale per reset env and hands it to `apply`."""

    name = "scale"
    minimum, strict = 0.0, False

    def __init__(self, scale: Scale) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.low, self.high = _parse_scale(f"{type(self).__name__} {self.name}", scale, self.minimum, self.strict)

    def apply(self, physics: PhysicsParams, ids: np.ndarray, scale: np.ndarray) -> None:
        raise NotImplementedError

    def _humanoid(self) -> HumanoidEnv:
        parent: EnvBase | None = self.parent
        base = getattr(parent, "base_env", parent)
        if not isinstance(base, HumanoidEnv):
            raise TypeError(f"{type(self).__name__} needs a HumanoidEnv underneath, found {type(base).__name__}")
        return base

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        env = self._humanoid()
        ids = env.reset_ids(tensordict)
        if ids.size:
            draw = torch.rand(ids.size, generator=env.rng, dtype=torch.float64).numpy()
            self.apply(env.physics, ids, self.low + (self.high - self.low) * draw)
        return tensordict

    def __repr__(self) -> str:
        value = self.low if self.low == self.high else (self.low, self.high)
        return f"{type(self).__name__}({value})"


class FrictionPerturbation(PhysicsPerturbation):
    """Scales the friction of every contact, feet on the floor included (x0.4: the paper's
    low-friction case)."""

    name = "friction scale"

    def apply(self, physics: PhysicsParams, ids: np.ndarray, scale: np.ndarray) -> None:
        physics.set_friction(ids, scale)


class GravityPerturbation(PhysicsPerturbation):
    """Scales the gravity vector (x1.5 is the paper's high-gravity case)."""

    name = "gravity scale"

    def apply(self, physics: PhysicsParams, ids: np.ndarray, scale: np.ndarray) -> None:
        physics.set_gravity_scale(ids, scale)


class MassPerturbation(PhysicsPerturbation):
    """Scales the mass and inertia of the humanoid's bodies."""

    name = "mass scale"
    strict = True

    def apply(self, physics: PhysicsParams, ids: np.ndarray, scale: np.ndarray) -> None:
        physics.set_mass(ids, scale)
