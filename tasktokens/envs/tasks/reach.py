"""Reach: bring the right hand to a target point (SPEC section 4).

Goal (3): target - root in the heading frame. A new target every U{90..119} steps: offset from the
root's current ground point by U(-0.75, 0.75) m along each world axis, at a height U(0.05, 1.6) m.
Reward exp(-4 |p_target - p_hand|^2). Success per target: from step 60 after the change until the
next change, the hand stays within 0.2 m.
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.envs.markers import sphere
from tasktokens.envs.priors import (
    NEAR_STEPS,
    RIGHT_HAND,
    TRANSLATION,
    Prior,
    PriorState,
    TargetFrames,
    as_float64,
    default_times,
)
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, WALK_STARTS, head_and_pelvis, task_spec
from tasktokens.envs.tasks.segments import SegmentTracker
from tasktokens.envs.text import REACH

SEGMENT_STEPS = (90, 119)
GRACE_STEPS = 60
OFFSET = 0.75
HEIGHT = (0.05, 1.6)
TOLERANCE = 0.2
HAND = "right_hand"

def far_time_for_reach(steps_to_reach: torch.Tensor, dt: float) -> torch.Tensor:
    """When the far Reach target is due: max(steps_to_reach - 10, 3) steps ahead (reference rule)."""
    return (steps_to_reach - NEAR_STEPS).clamp_min(3).double() * dt


class ReachTask(Task):
    name = "reach"
    start_clips = WALK_STARTS
    default_prompt = REACH
    goal_text = "bring the right hand to a target point, new every 90-119 steps"
    success_text = "from step 60 after a change until the next, the hand within 0.2 m of the target"

    def bind(self, env) -> None:
        super().bind(env)
        n = self.num_envs
        self.tracker = SegmentTracker(n, GRACE_STEPS)
        self.target = np.zeros((n, 3))
        self.distance = np.zeros(n)
        self.hand = env.body_index(HAND)
        self.head = env.body_index("head")

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, 3)

    def _draw_targets(self, ids: np.ndarray, ctx: StepContext) -> None:
        n = len(ids)
        root = ctx.bodies.pos[ids, 0]
        self.target[ids, 0] = root[:, 0] + self.uniform(n, -OFFSET, OFFSET)
        self.target[ids, 1] = root[:, 1] + self.uniform(n, -OFFSET, OFFSET)
        self.target[ids, 2] = self.uniform(n, *HEIGHT)
        lengths = torch.randint(SEGMENT_STEPS[0], SEGMENT_STEPS[1] + 1, (n,), generator=self.generator).numpy()
        self.tracker.start(ids, lengths)

    def _hand_distance(self, ctx: StepContext) -> np.ndarray:
        return np.linalg.norm(ctx.bodies.pos[:, self.hand] - self.target, axis=-1)

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        self._draw_targets(env_ids, ctx)
        self.distance[env_ids] = self._hand_distance(ctx)[env_ids]

    def after_step(self, ctx: StepContext) -> None:
        self.distance = self._hand_distance(ctx)

    def reward(self, ctx: StepContext) -> np.ndarray:
        return np.exp(-4 * self.distance**2)

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        success, valid, change = self.tracker.advance(self.distance <= TOLERANCE, ended)
        if change.size:
            self._draw_targets(change, ctx)
        return success, valid

    def prior(self, ctx: PriorState) -> Prior:
        """Only the far token: the right hand at the target, due when the grace period ends."""
        n = self.num_envs
        frames = TargetFrames.hidden(n)
        frames.time = default_times(n, dt=self.env.control_dt)
        steps_to_reach = (GRACE_STEPS - torch.from_numpy(self.tracker.steps)).clamp_min(0)
        frames.time[:, NEAR_STEPS] = far_time_for_reach(steps_to_reach, self.env.control_dt)
        frames.pos[:, NEAR_STEPS, RIGHT_HAND] = as_float64(self.target)
        frames.slots[:, NEAR_STEPS, RIGHT_HAND, TRANSLATION] = True
        frames.visible[:, NEAR_STEPS] = True
        return Prior(frames)

    def markers(self, env_id: int) -> list:
        return [sphere(self.target[env_id], 0.06, (1.0, 0.1, 0.1, 1))]

    def focus(self, env_id: int) -> list:
        return [self.target[env_id]]

    def observe(self, ctx: StepContext) -> dict:
        return {
            keys.TASK_GOAL: ctx.to_heading_frame(self.target - ctx.root).astype(np.float32),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.distance.astype(np.float32)[:, None],
        }
