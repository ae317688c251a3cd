"""The MaskedMimic-style state observation, in the root's heading frame (yaw removed).

Layout per env: root height (1); positions of the non-root bodies relative to the root (3 per
body); rotations of all bodies as 6-D tan-norm, i.e. their x then z axis (6 per body); linear and
angular velocities of all bodies (3 + 3 per body). For our 15-body humanoid: 1 + 42 + 90 + 45 + 45
= 223 values.

Computed with numpy on the simulator's arrays: on these small arrays a numpy op costs a few
microseconds against torch's 5-10, and this runs every control step.
"""

from __future__ import annotations

import numpy as np
import torch

from tasktokens.envs.sim import BodyState


def observation_size(num_bodies: int) -> int:
    return 1 + 3 * (num_bodies - 1) + 6 * num_bodies + 6 * num_bodies


def heading(rot: np.ndarray) -> np.ndarray:
    """Yaw of the root body's x axis from body rotation matrices (N, bodies, 3, 3) -> (N,)."""
    return np.arctan2(rot[:, 0, 1, 0], rot[:, 0, 0, 0])


def state_observation(bodies: BodyState, yaw: np.ndarray) -> torch.Tensor:
    """(N, observation_size) float32 from numpy world-frame kinematics and the root's heading."""
    n = bodies.pos.shape[0]
    c, s = np.cos(yaw), np.sin(yaw)
    # Row vectors times Rz(yaw) = the vectors turned by -yaw, into the heading frame.
    turn = np.zeros((n, 3, 3))
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1], turn[:, 2, 2] = c, -s, s, c, 1.0
    axes = bodies.rot[..., ::2].swapaxes(-1, -2).reshape(n, -1, 3)  # per body: x axis, z axis
    vectors = np.concatenate((bodies.pos[:, 1:] - bodies.pos[:, :1], axes, bodies.lin_vel, bodies.ang_vel), axis=1)
    obs = np.empty((n, 1 + 3 * vectors.shape[1]), dtype=np.float32)
    obs[:, 0] = bodies.pos[:, 0, 2]
    obs[:, 1:] = np.matmul(vectors, turn).reshape(n, -1)
    return torch.from_numpy(obs)
