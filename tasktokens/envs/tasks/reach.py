"""Reach: bring the right hand to a target point (SPEC section 4).

Goal (3): target - root in the heading frame. A new target every U{90..119} steps: offset from the
root's current ground point by U(-0.75, 0.75) m along each world axis, at a height U(0.05, 1.6) m.
Reward exp(-4 |p_target - p_hand|^2). Success per target: from step 60 after the change until the
next change, the hand stays within 0.2 m.
"""

from __future__ import annotations

import torch
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, head_and_pelvis, task_spec, uniform
from tasktokens.envs.tasks.segments import SegmentTracker

SEGMENT_STEPS = (90, 119)
GRACE_STEPS = 60
OFFSET = 0.75
HEIGHT = (0.05, 1.6)
TOLERANCE = 0.2
HAND = "right_hand"


class ReachTask(Task):
    name = "reach"

    def bind(self, env) -> None:
        super().bind(env)
        n = self.num_envs
        self.tracker = SegmentTracker(n, GRACE_STEPS)
        self.target = torch.zeros(n, 3, dtype=torch.float64)
        self.distance = torch.zeros(n, dtype=torch.float64)
        self.hand = env.body_index(HAND)
        self.head = env.body_index("head")

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, 3)

    def _draw_targets(self, ids: torch.Tensor, ctx: StepContext) -> None:
        n, g = len(ids), self.generator
        root = ctx.bodies.pos[ids, 0]
        self.target[ids, 0] = root[:, 0] + uniform(n, -OFFSET, OFFSET, g)
        self.target[ids, 1] = root[:, 1] + uniform(n, -OFFSET, OFFSET, g)
        self.target[ids, 2] = uniform(n, *HEIGHT, g)
        lengths = torch.randint(SEGMENT_STEPS[0], SEGMENT_STEPS[1] + 1, (n,), generator=g)
        self.tracker.start(ids, lengths)

    def reset(self, env_ids: torch.Tensor, ctx: StepContext) -> None:
        self._draw_targets(env_ids, ctx)
        self.distance[env_ids] = (ctx.bodies.pos[env_ids, self.hand] - self.target[env_ids]).norm(dim=-1)

    def reward(self, ctx: StepContext) -> torch.Tensor:
        self.distance = (ctx.bodies.pos[:, self.hand] - self.target).norm(dim=-1)
        return torch.exp(-4 * self.distance**2).float()

    def update(self, ctx: StepContext, ended: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.tracker.record(self.distance <= TOLERANCE)
        due = self.tracker.due()
        success, valid = self.tracker.close(due | ended)
        change = (due & ~ended).nonzero().squeeze(-1)
        if len(change):
            self._draw_targets(change, ctx)
        return success, valid

    def markers(self, env_id: int) -> list:
        from tasktokens.envs.render import sphere

        return [sphere(self.target[env_id].numpy(), 0.06, (1.0, 0.1, 0.1, 1))]

    def focus(self, env_id: int) -> list:
        return [self.target[env_id].numpy()]

    def observe(self, ctx: StepContext) -> dict:
        return {
            keys.TASK_GOAL: ctx.to_heading_frame(self.target - ctx.bodies.pos[:, 0]).float(),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.distance.float().unsqueeze(-1),
        }
