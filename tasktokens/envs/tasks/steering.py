"""Steering: Direction plus a target facing, so the humanoid may walk sideways or backwards.

Goal (5): the Direction goal (3) and the target facing direction in the heading frame (2). The
facing target is redrawn with the direction: uniform with probability 0.2 (per env), otherwise
turned by U(-1.57, 1.57) rad. Reward 0.7 r_direction + 0.3 max(0, facing . target facing).
Success per segment: after an 80-step grace period, speed error <= 20% and facing error <= 45
degrees at every step.
"""

from __future__ import annotations

import math

import numpy as np

from tasktokens.envs.markers import arrow
from tasktokens.envs.priors import (
    HEAD,
    HEAD_WALK_HEIGHT,
    NEAR_STEPS,
    PELVIS,
    PELVIS_WALK_HEIGHT,
    ROOT,
    Prior,
    PriorState,
    as_float64,
    walking_frames,
)
from tasktokens.envs.tasks.base import StepContext
from tasktokens.envs.tasks.common import wrap_angle
from tasktokens.envs.tasks.direction import MAX_TURN, UNIFORM_PROB, DirectionTask

FACING_TOLERANCE = math.radians(45.0)


class SteeringTask(DirectionTask):
    name = "steering"
    goal_text = "Direction plus a target facing: walk sideways or backwards while facing it"
    success_text = "after an 80-step grace, speed within +-20% and facing within 45 deg at every step of the segment"
    grace_steps = 80
    goal_size = 5

    def bind(self, env) -> None:
        super().bind(env)
        self.facing = np.zeros(self.num_envs)  # target facing, world yaw
        self.facing_direction = np.zeros((self.num_envs, 2))
        self.facing_error = np.zeros(self.num_envs)

    def _draw_goals(self, ids: np.ndarray, first: bool) -> None:
        super()._draw_goals(ids, first)
        n = len(ids)
        fresh = np.ones(n, dtype=bool) if first else self.rand(n) < UNIFORM_PROB
        turned = wrap_angle(self.facing[ids] + self.uniform(n, -MAX_TURN, MAX_TURN))
        self.set_facing(ids, np.where(fresh, self.uniform(n, -math.pi, math.pi), turned))

    def set_facing(self, ids: np.ndarray, facing) -> None:
        """Give envs ids a new target facing (world yaw)."""
        self.facing[ids] = facing
        self.facing_direction[ids] = np.stack((np.cos(self.facing[ids]), np.sin(self.facing[ids])), axis=-1)

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        super().reset(env_ids, ctx)
        self.facing_error[env_ids] = 0.0

    def after_step(self, ctx: StepContext) -> None:
        super().after_step(ctx)
        self.facing_error = np.abs(wrap_angle(ctx.heading - self.facing))

    def reward(self, ctx: StepContext) -> np.ndarray:
        return 0.7 * super().reward(ctx) + 0.3 * np.maximum(np.cos(self.facing_error), 0.0)

    def success_condition(self, ctx: StepContext) -> np.ndarray:
        return super().success_condition(ctx) & (self.facing_error <= FACING_TOLERANCE)

    def success_condition_1s(self, ctx: StepContext) -> np.ndarray:
        return super().success_condition_1s(ctx) & (self.facing_error <= FACING_TOLERANCE)

    def prior(self, ctx: PriorState) -> Prior:
        """Walk straight along the target direction while turning to the target facing at TURN_RATE:
        near tokens t+5..t+10 with root velocity and heading and the pelvis, and the far token with the
        head facing the target."""
        frames = walking_frames(ctx, as_float64(self.direction), as_float64(self.speed), as_float64(self.facing), self.dt,
                                {PELVIS: PELVIS_WALK_HEIGHT, HEAD: HEAD_WALK_HEIGHT}, arc=False)
        near = slice(4, NEAR_STEPS)
        frames.visible[:, near] = True
        frames.visible[:, NEAR_STEPS] = True
        frames.slots[:, near, PELVIS] = True
        frames.slots[:, near, ROOT] = True
        frames.slots[:, NEAR_STEPS, HEAD] = True
        return Prior(frames)

    def markers(self, env_id: int) -> list:
        start = self.env.sim.xpos[env_id, 1] + [0.0, 0.0, 0.6]
        facing = arrow(start, [*self.facing_direction[env_id], 0.0], 0.8, (1.0, 0.6, 0.0, 1))
        return [*super().markers(env_id), facing]

    def goal(self, ctx: StepContext) -> np.ndarray:
        return np.concatenate((super().goal(ctx), ctx.to_heading_frame(self.facing_direction)), axis=-1)
