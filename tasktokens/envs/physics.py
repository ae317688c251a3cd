"""Per-simulation physics parameters: contact friction scale, gravity vector, body-mass scale.

Each simulation of the batch runs on its own copy of the fields, scaled from the model's nominal
values (never compounded: setting a scale of 0.5 twice gives 0.5). The current values are what the
env echoes under ("physics", ...), so a critic, a logger or a sweep can see them.
"""

from __future__ import annotations

import numpy as np

from tasktokens.envs.sim import BatchedSim


def _check_finite(name: str, values: np.ndarray, minimum: float | None = None, strict: bool = False) -> None:
    if not np.isfinite(values).all():
        raise ValueError(f"{name} must be finite, got {values.tolist()}")
    if minimum is not None:
        bad = (values <= minimum) if strict else (values < minimum)
        if bad.any():
            op = ">" if strict else ">="
            raise ValueError(f"{name} must be {op} {minimum}, got {values[bad].tolist()}")


def _ids_values(ids, values) -> tuple[np.ndarray, np.ndarray]:
    """Ids (array-like, or a tensor) and one value per id, or one value for all of them."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    return ids, np.broadcast_to(np.asarray(values, dtype=np.float64), (ids.size,)).copy()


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
        self.nominal_gravity = model.opt.gravity.copy()
        n = sim.num_sims
        self.version = 0  # bumped by every change, so that readers can cache what they derive
        self.friction = np.ones(n)
        self.gravity = np.tile(self.nominal_gravity, (n, 1))
        self.mass = np.ones(n)

    def set_friction(self, ids, scale) -> None:
        """Friction of every geom = nominal * scale (scale >= 0), for simulations ids."""
        ids, scale = _ids_values(ids, scale)
        _check_finite("friction scale", scale, minimum=0.0)
        self._friction[ids] = self._nominal_friction[None] * scale[:, None, None]
        self.friction[ids] = scale
        self.version += 1

    def set_gravity(self, ids, gravity) -> None:
        """Gravity vector (m/s^2, world frame) of simulations ids, (len(ids), 3) or (3,)."""
        ids = np.asarray(ids, dtype=np.int64)
        gravity = np.broadcast_to(np.asarray(gravity, dtype=np.float64), (ids.size, 3))
        _check_finite("gravity", gravity)
        self._gravity[ids] = gravity
        self.gravity[ids] = gravity
        self.version += 1
        self.sim.batch.set_const(ids)

    def set_gravity_scale(self, ids, scale) -> None:
        """Gravity = nominal * scale (scale >= 0), for simulations ids."""
        ids, scale = _ids_values(ids, scale)
        _check_finite("gravity scale", scale, minimum=0.0)
        self.set_gravity(ids, self.nominal_gravity * scale[:, None])

    def set_mass(self, ids, scale) -> None:
        """The humanoid's body masses and inertias = nominal * scale (scale > 0), for simulations
        ids; bodies a task adds (a box) keep theirs."""
        ids, scale = _ids_values(ids, scale)
        _check_finite("mass scale", scale, minimum=0.0, strict=True)
        bodies = self._humanoid_bodies
        self._mass[ids, bodies] = self._nominal_mass[None, bodies] * scale[:, None]
        self._inertia[ids, bodies] = self._nominal_inertia[None, bodies] * scale[:, None, None]
        self.mass[ids] = scale
        self.version += 1
        self.sim.batch.set_const(ids)
