"""Steering: Direction plus a target facing, so the humanoid may walk sideways or backwards.

Goal (5): the Direction goal (3) and the target facing direction in the heading frame (2). The
facing target is redrawn with the direction: uniform with probability 0.2 (per env), otherwise
turned by U(-1.57, 1.57) rad. Reward 0.7 r_direction + 0.3 max(0, facing . target facing).
Success per segment: after an 80-step grace period, speed error <= 20% and facing error <= 45
degrees at every step.
"""

from __future__ import annotations

import math

import torch

from tasktokens.envs.tasks.base import StepContext
from tasktokens.envs.tasks.common import uniform, wrap_angle
from tasktokens.envs.tasks.direction import MAX_TURN, UNIFORM_PROB, DirectionTask

FACING_TOLERANCE = math.radians(45.0)


class SteeringTask(DirectionTask):
    name = "steering"
    grace_steps = 80
    goal_size = 5

    def bind(self, env) -> None:
        super().bind(env)
        self.facing = torch.zeros(self.num_envs, dtype=torch.float64)  # target facing, world yaw
        self.facing_direction = torch.zeros(self.num_envs, 2, dtype=torch.float64)
        self.facing_error = torch.zeros(self.num_envs, dtype=torch.float64)

    def _draw_goals(self, ids: torch.Tensor, first: bool) -> None:
        super()._draw_goals(ids, first)
        n, g = len(ids), self.generator
        fresh = torch.ones(n, dtype=torch.bool) if first else torch.rand(n, generator=g) < UNIFORM_PROB
        turned = wrap_angle(self.facing[ids] + uniform(n, -MAX_TURN, MAX_TURN, g))
        self.set_facing(ids, torch.where(fresh, uniform(n, -math.pi, math.pi, g), turned))

    def set_facing(self, ids: torch.Tensor, facing: torch.Tensor) -> None:
        """Give envs ids a new target facing (world yaw)."""
        self.facing[ids] = torch.as_tensor(facing, dtype=torch.float64)
        self.facing_direction[ids] = torch.stack((torch.cos(self.facing[ids]), torch.sin(self.facing[ids])), -1)

    def reset(self, env_ids: torch.Tensor, ctx: StepContext) -> None:
        super().reset(env_ids, ctx)
        self.facing_error[env_ids] = 0.0

    def reward(self, ctx: StepContext) -> torch.Tensor:
        r_direction = super().reward(ctx)
        self.facing_error = wrap_angle(ctx.heading - self.facing).abs()
        return 0.7 * r_direction + 0.3 * torch.cos(self.facing_error).clamp_min(0.0).float()

    def success_condition(self, ctx: StepContext) -> torch.Tensor:
        return super().success_condition(ctx) & (self.facing_error <= FACING_TOLERANCE)

    def markers(self, env_id: int) -> list:
        from tasktokens.envs.render import arrow

        start = self.env.sim.xpos[env_id, 1] + [0.0, 0.0, 0.6]
        facing = arrow(start, [*self.facing_direction[env_id].tolist(), 0.0], 0.8, (1.0, 0.6, 0.0, 1))
        return [*super().markers(env_id), facing]

    def goal(self, ctx: StepContext) -> torch.Tensor:
        return torch.cat((super().goal(ctx), ctx.to_heading_frame(self.facing_direction)), dim=-1)
