"""Direction: move along a target direction at a target speed (SPEC section 4).

Goal (3): the target direction in the heading frame (2) and the target speed (1). Every 199 steps
a new goal: with probability 0.2 a uniform direction and a speed in [1.2, 6] m/s, otherwise the
direction turns by U(-1.57, 1.57) rad and the speed moves by U(-0.3, 0.3) (kept in [1.2, 6]);
then the speed is 0 with probability 0.05. Every coin is drawn per env (SPEC fix: the reference
drew the 0.2 coin once per batch).

Reward from the root's planar velocity v over the step: u = v . dir, e = (s* - u) / s* (s* - u
when s* = 0), t = |v - u dir| (SPEC fix: the norm, not the sum of components); r = exp(-(10 e^2 +
0.1 t^2)), and 0 when u < -0.5. Success per 199-step segment: after a 60-step grace period,
|e| <= 0.2 at every step.
"""

from __future__ import annotations

import math

import torch
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, head_and_pelvis, task_spec, uniform, wrap_angle
from tasktokens.envs.tasks.segments import SegmentTracker

SEGMENT_STEPS = 199
GRACE_STEPS = 60
UNIFORM_PROB = 0.2
MAX_TURN = 1.57
SPEED_RANGE = (1.2, 6.0)
SPEED_STEP = 0.3
STOP_PROB = 0.05
SPEED_TOLERANCE = 0.2
MIN_TARGET_SPEED = 1e-6  # below it a target counts as "stand still": the error is absolute


def direction_reward(velocity: torch.Tensor, direction: torch.Tensor, speed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(reward, speed error e) for planar velocities (N, 2), unit directions (N, 2), speeds (N,)."""
    along = (velocity * direction).sum(-1)
    still = speed < MIN_TARGET_SPEED
    error = torch.where(still, speed - along, (speed - along) / speed.clamp_min(MIN_TARGET_SPEED))
    tangential = (velocity - along.unsqueeze(-1) * direction).norm(dim=-1)
    reward = torch.exp(-(10 * error**2 + 0.1 * tangential**2))
    return torch.where(along < -0.5, torch.zeros_like(reward), reward), error


class DirectionTask(Task):
    name = "direction"
    grace_steps = GRACE_STEPS
    goal_size = 3

    def bind(self, env) -> None:
        super().bind(env)
        n = self.num_envs
        self.tracker = SegmentTracker(n, self.grace_steps)
        self.angle = torch.zeros(n, dtype=torch.float64)  # target direction, world yaw
        self.direction = torch.zeros(n, 2, dtype=torch.float64)  # the same as a unit vector
        self.speed = torch.zeros(n, dtype=torch.float64)
        self.prev_root = torch.zeros(n, 2, dtype=torch.float64)
        self.speed_error = torch.zeros(n, dtype=torch.float64)
        self.dt = env.control_dt
        self.head = env.body_index("head")

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, self.goal_size)

    # ---------------------------------------------------------------- goals
    def _draw_goals(self, ids: torch.Tensor, first: bool) -> None:
        n, g = len(ids), self.generator
        fresh = torch.ones(n, dtype=torch.bool) if first else torch.rand(n, generator=g) < UNIFORM_PROB
        turned = wrap_angle(self.angle[ids] + uniform(n, -MAX_TURN, MAX_TURN, g))
        angle = torch.where(fresh, uniform(n, -math.pi, math.pi, g), turned)
        nudged = (self.speed[ids] + uniform(n, -SPEED_STEP, SPEED_STEP, g)).clamp(*SPEED_RANGE)
        speed = torch.where(fresh, uniform(n, *SPEED_RANGE, g), nudged)
        self.set_goal(ids, angle, torch.where(torch.rand(n, generator=g) < STOP_PROB, torch.zeros_like(speed), speed))

    def set_goal(self, ids: torch.Tensor, angle: torch.Tensor, speed: torch.Tensor) -> None:
        """Give envs ids a new target (world yaw, m/s) and open a new success segment."""
        self.angle[ids] = torch.as_tensor(angle, dtype=torch.float64)
        self.direction[ids] = torch.stack((torch.cos(self.angle[ids]), torch.sin(self.angle[ids])), dim=-1)
        self.speed[ids] = torch.as_tensor(speed, dtype=torch.float64)
        self.tracker.start(ids, SEGMENT_STEPS)

    def reset(self, env_ids: torch.Tensor, ctx: StepContext) -> None:
        self._draw_goals(env_ids, first=True)
        self.prev_root[env_ids] = ctx.bodies.pos[env_ids, 0, :2]
        self.speed_error[env_ids] = 0.0

    def _on_goal_change(self, ids: torch.Tensor) -> None:
        self._draw_goals(ids, first=False)

    # --------------------------------------------------------- per step
    def reward(self, ctx: StepContext) -> torch.Tensor:
        root = ctx.bodies.pos[:, 0, :2]
        velocity = (root - self.prev_root) / self.dt
        self.prev_root = root.clone()
        reward, self.speed_error = direction_reward(velocity, self.direction, self.speed)
        return reward.float()

    def success_condition(self, ctx: StepContext) -> torch.Tensor:
        return self.speed_error.abs() <= SPEED_TOLERANCE

    def update(self, ctx: StepContext, ended: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.tracker.record(self.success_condition(ctx))
        due = self.tracker.due()
        success, valid = self.tracker.close(due | ended)
        change = (due & ~ended).nonzero().squeeze(-1)
        if len(change):
            self._on_goal_change(change)
        return success, valid

    def markers(self, env_id: int) -> list:
        from tasktokens.envs.render import arrow

        start = self.env.sim.xpos[env_id, 1] * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.05]
        direction = [*self.direction[env_id].tolist(), 0.0]
        return [arrow(start, direction, 0.3 * float(self.speed[env_id]), (0.1, 0.9, 0.2, 1))]

    def goal(self, ctx: StepContext) -> torch.Tensor:
        return torch.cat((ctx.to_heading_frame(self.direction), self.speed.unsqueeze(-1)), dim=-1)

    def observe(self, ctx: StepContext) -> dict:
        return {
            keys.TASK_GOAL: self.goal(ctx).float(),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.speed_error.abs().float().unsqueeze(-1),
        }
