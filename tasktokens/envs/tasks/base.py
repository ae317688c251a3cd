"""The task interface: what a task adds to HumanoidEnv (goal, reward, termination, success).

HumanoidEnv owns the physics, resets, falls and the state observation; a task is a small object
with hooks, in the manner of dm_control's composer.Task. Every hook is batched over the envs:
tensors are (N, ...) and no hook loops over envs in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import torch
from torchrl.data import Composite

from tasktokens.envs.sim import BodyState

if TYPE_CHECKING:
    from tasktokens.envs.humanoid import HumanoidEnv


@dataclass
class StepContext:
    """What a task sees after a physics step (or after a reset)."""

    bodies: BodyState  # world-frame body kinematics, float64, (N, bodies, ...)
    heading: torch.Tensor  # root yaw, (N,)
    qpos: torch.Tensor  # (N, nq) float64
    qvel: torch.Tensor  # (N, nv) float64
    action: torch.Tensor | None  # the applied action in [-1, 1], (N, nu); None at reset
    episode_step: torch.Tensor  # control steps since each env's episode began, (N,)
    _turn: tuple[torch.Tensor, torch.Tensor] | None = None

    def to_heading_frame(self, vectors: torch.Tensor) -> torch.Tensor:
        """World-frame vectors (N, ..., 2 or 3) turned into each env's heading frame (yaw removed)."""
        if self._turn is None:
            self._turn = (torch.cos(self.heading), torch.sin(self.heading))
        c, s = self._turn
        while c.dim() < vectors.dim() - 1:
            c, s = c.unsqueeze(-1), s.unsqueeze(-1)
        x, y = vectors[..., 0], vectors[..., 1]
        turned = (c * x + s * y, c * y - s * x)
        return torch.stack((*turned, *vectors[..., 2:].unbind(-1)), dim=-1)


class Task:
    """Base class: a task with no goal, no reward and no termination of its own.

    Subclasses override what they need. `bind` is called once by the env, before any reset.
    """

    name = "none"
    faces_forward = False  # episodes start facing +x (the env's random heading is not applied)

    def edit_scene(self, spec: mujoco.MjSpec) -> None:
        """Add task bodies (boxes, markers) to the humanoid's scene before it is compiled."""

    def bind(self, env: "HumanoidEnv") -> None:
        """Attach to the env: its size, device, random generator and simulations."""
        self.env = env
        self.num_envs = env.num_envs
        self.device = env.device
        self.generator = env.rng

    def observation_spec(self) -> Composite:
        """Spec of the entries `observe` writes (batch dims included)."""
        return Composite(shape=(self.num_envs,))

    def reset(self, env_ids: torch.Tensor, ctx: StepContext) -> None:
        """Start new episodes in envs env_ids (sample goals)."""

    def observe(self, ctx: StepContext) -> dict:
        """Task entries of the observation, keyed as in observation_spec."""
        return {}

    def reward(self, ctx: StepContext) -> torch.Tensor:
        """(N,) reward of the step that led to ctx."""
        return torch.zeros(self.num_envs)

    def terminated(self, ctx: StepContext) -> torch.Tensor:
        """(N,) bool: task-specific termination (falls are the env's)."""
        return torch.zeros(self.num_envs, dtype=torch.bool)

    def markers(self, env_id: int) -> list:
        """Targets to draw when rendering env env_id: tasktokens.envs.render marker tuples."""
        return []

    def focus(self, env_id: int) -> list:
        """World points (besides the humanoid) a rendering camera should keep in view."""
        return []

    def update(self, ctx: StepContext, ended: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """After the step's reward: book success, move the goal schedule on.

        `ended` (N,) bool marks episodes that end at this step. Returns (success, valid), (N,)
        bool: the results of the success windows that closed at this step.
        """
        none = torch.zeros(self.num_envs, dtype=torch.bool)
        return none, none
