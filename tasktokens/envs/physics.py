"""Per-simulation physics parameters: contact friction scale, gravity vector, body-mass scale.

Each simulation of the batch runs on its own copy of the fields, scaled from the model's nominal
values (never compounded: setting a scale of 0.5 twice gives 0.5). The current values are what the
env echoes under ("physics", ...), so a critic, a logger or a sweep can see them.
"""

from __future__ import annotations

import numpy as np
import torch

from tasktokens.envs.sim import BatchedSim


def _check_finite(name: str, values: torch.Tensor, minimum: float | None = None, strict: bool = False) -> None:
    if not torch.isfinite(values).all():
        raise ValueError(f"{name} must be finite, got {values.tolist()}")
    if minimum is not None:
        bad = (values <= minimum) if strict else (values < minimum)
        if bad.any():
            op = ">" if strict else ">="
            raise ValueError(f"{name} must be {op} {minimum}, got {values[bad].tolist()}")


class PhysicsParams:
    """Friction, gravity and mass of every simulation in a BatchedSim.

    The friction scale multiplies the friction of every geom of the scene, the floor and the feet
    included. MuJoCo gives a contact the larger friction of its two geoms, so scaling only the
    floor would change nothing where the humanoid's own geoms are rougher; scaling all of them
    makes every contact's friction scale x nominal, as a slippery floor does.
    """

    def __init__(self, sim: BatchedSim) -> None:
        self.sim = sim
        model = sim.model
        self._friction = sim.batch.expand("geom_friction")
        self._gravity = sim.batch.expand("opt.gravity")
        self._mass = sim.batch.expand("body_mass")
        self._inertia = sim.batch.expand("body_inertia")
        self._nominal_friction = model.geom_friction.copy()
        self._humanoid_bodies = slice(1, 1 + sim.num_bodies)
        self._nominal_mass = model.body_mass.copy()
        self._nominal_inertia = model.body_inertia.copy()
        self.nominal_gravity = torch.tensor(model.opt.gravity.copy())
        n = sim.num_sims
        self.version = 0  # bumped by every change, so that readers can cache what they derive
        self.friction = torch.ones(n, dtype=torch.float64)
        self.gravity = self.nominal_gravity.repeat(n, 1)
        self.mass = torch.ones(n, dtype=torch.float64)

    def set_friction(self, ids: torch.Tensor, scale: torch.Tensor) -> None:
        """Friction of every geom = nominal * scale (scale >= 0), for simulations ids."""
        scale = torch.as_tensor(scale, dtype=torch.float64).expand(len(ids))
        _check_finite("friction scale", scale, minimum=0.0)
        self._friction[ids.numpy()] = self._nominal_friction[None] * scale.numpy()[:, None, None]
        self.friction[ids] = scale
        self.version += 1

    def set_gravity(self, ids: torch.Tensor, gravity: torch.Tensor) -> None:
        """Gravity vector (m/s^2, world frame) of simulations ids, (len(ids), 3) or (3,)."""
        gravity = torch.as_tensor(gravity, dtype=torch.float64).expand(len(ids), 3)
        _check_finite("gravity", gravity)
        self._gravity[ids.numpy()] = gravity.numpy()
        self.gravity[ids] = gravity
        self.version += 1
        self.sim.batch.set_const(ids.numpy())

    def set_gravity_scale(self, ids: torch.Tensor, scale: torch.Tensor) -> None:
        """Gravity = nominal * scale (scale >= 0), for simulations ids."""
        scale = torch.as_tensor(scale, dtype=torch.float64).expand(len(ids))
        _check_finite("gravity scale", scale, minimum=0.0)
        self.set_gravity(ids, self.nominal_gravity * scale[:, None])

    def set_mass(self, ids: torch.Tensor, scale: torch.Tensor) -> None:
        """The humanoid's body masses and inertias = nominal * scale (scale > 0), for simulations
        ids; bodies a task adds (a box) keep theirs."""
        scale = torch.as_tensor(scale, dtype=torch.float64).expand(len(ids))
        _check_finite("mass scale", scale, minimum=0.0, strict=True)
        idx, s = ids.numpy(), scale.numpy()
        bodies = self._humanoid_bodies
        self._mass[idx, bodies] = self._nominal_mass[None, bodies] * s[:, None]
        self._inertia[idx, bodies] = self._nominal_inertia[None, bodies] * s[:, None, None]
        self.mass[ids] = scale
        self.version += 1
        self.sim.batch.set_const(idx)
