"""Direction: move along a target direction at a target speed (SPEC section 4).

Goal (3): the target direction in the heading frame (2) and the target speed (1). Every 199 steps
a new goal: with probability 0.2 a uniform direction and a speed in [1.2, 6] m/s, otherwise the
direction turns by U(-1.57, 1.57) rad and the speed moves by U(-0.3, 0.3) (kept in [1.2, 6]);
then the speed is 0 with probability 0.05. Every coin is drawn per env (SPEC fix: the reference
drew the 0.2 coin once per batch).

Reward from the root's planar velocity v over the step: u = v . dir, e = (s* - u) / s* (s* - u
when s* = 0), t = |v - u dir| (SPEC fix: the norm, not the sum of components); r = exp(-(10 e^2 +
0.1 t^2)), and 0 when u < -0.5. Success per 199-step segment: after a 60-step grace period,
|e| <= 0.2 at every step. Beside it, labelled as ours (("task", "success_1s")): the same rule on
the velocity averaged over the last second (30 steps), since no gait of the clips keeps its
per-step speed inside +-20% (benchmarks/direction_envelope.py).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torchrl.data import Binary, Composite

from tasktokens import keys
from tasktokens.envs.markers import arrow
from tasktokens.envs.priors import (
    ENTRIES,
    NEAR_STEPS,
    NUM_TARGETS,
    PELVIS,
    PELVIS_WALK_HEIGHT,
    ROOT,
    TRANSLATION,
    Prior,
    PriorState,
    as_float64,
    walking_frames,
)
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, WALK_STARTS, head_and_pelvis, task_spec, wrap_angle
from tasktokens.envs.tasks.segments import SegmentTracker

SEGMENT_STEPS = 199
GRACE_STEPS = 60
UNIFORM_PROB = 0.2
MAX_TURN = 1.57
SPEED_RANGE = (1.2, 6.0)
SPEED_STEP = 0.3
STOP_PROB = 0.05
SPEED_TOLERANCE = 0.2
AVERAGE_STEPS = 30  # one second: the window of the averaged rule
MIN_TARGET_SPEED = 1e-6  # below it a target counts as "stand still": the error is absolute


def direction_reward(velocity: np.ndarray, direction: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(reward, speed error e) for planar velocities (N, 2), unit directions (N, 2), speeds (N,)."""
    along = (velocity * direction).sum(-1)
    still = speed < MIN_TARGET_SPEED
    error = np.where(still, speed - along, (speed - along) / np.maximum(speed, MIN_TARGET_SPEED))
    tangential = np.linalg.norm(velocity - along[:, None] * direction, axis=-1)
    reward = np.exp(-(10 * error**2 + 0.1 * tangential**2))
    return np.where(along < -0.5, 0.0, reward), error


def jc_slots() -> torch.Tensor:
    """(NUM_TARGETS, ENTRIES, 2) bool, the [translation, rotation] slots that Direction's J.C. prior
    shows: the pelvis and the root velocity in the t+10 token, the pelvis translation in the far
    token. Distillation conditions episodes this way too (training/masking.py)."""
    slots = torch.zeros(NUM_TARGETS, ENTRIES, 2, dtype=torch.bool)
    slots[NEAR_STEPS - 1, PELVIS] = True
    slots[NEAR_STEPS - 1, ROOT, TRANSLATION] = True
    slots[NEAR_STEPS, PELVIS, TRANSLATION] = True
    return slots


class DirectionTask(Task):
    name = "direction"
    start_clips = WALK_STARTS
    goal_text = "move along a target direction at a target speed (0 or 1.2-6 m/s), new every 199 steps"
    success_text = "after a 60-step grace, the speed along the target within +-20% at every step of the 199-step segment"
    grace_steps = GRACE_STEPS
    goal_size = 3

    def bind(self, env) -> None:
        super().bind(env)
        n = self.num_envs
        self.tracker = SegmentTracker(n, self.grace_steps)
        self.tracker_1s = SegmentTracker(n, self.grace_steps)  # the averaged rule's windows
        self.recent_velocity = np.zeros((n, AVERAGE_STEPS, 2))  # the last second's planar velocities
        self.speed_error_1s = np.zeros(n)
        self.result_1s = (np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))
        self.angle = np.zeros(n)  # target direction, world yaw
        self.direction = np.zeros((n, 2))  # the same as a unit vector
        self.speed = np.zeros(n)
        self.prev_root = np.zeros((n, 2))
        self.speed_error = np.zeros(n)
        self.dt = env.control_dt
        self.head = env.body_index("head")

    def observation_spec(self) -> Composite:
        spec = task_spec(self.num_envs, self.goal_size)
        spec[keys.SUCCESS_1S] = Binary(n=1, shape=(self.num_envs, 1), dtype=torch.bool)
        spec[keys.SUCCESS_1S_VALID] = Binary(n=1, shape=(self.num_envs, 1), dtype=torch.bool)
        return spec

    # ---------------------------------------------------------------- goals
    def _draw_goals(self, ids: np.ndarray, first: bool) -> None:
        n = len(ids)
        if first:
            angle, speed = self.uniform(n, -math.pi, math.pi), self.uniform(n, *SPEED_RANGE)
        else:
            fresh = self.rand(n) < UNIFORM_PROB
            turned = wrap_angle(self.angle[ids] + self.uniform(n, -MAX_TURN, MAX_TURN))
            angle = np.where(fresh, self.uniform(n, -math.pi, math.pi), turned)
            nudged = np.clip(self.speed[ids] + self.uniform(n, -SPEED_STEP, SPEED_STEP), *SPEED_RANGE)
            speed = np.where(fresh, self.uniform(n, *SPEED_RANGE), nudged)
        self.set_goal(ids, angle, np.where(self.rand(n) < STOP_PROB, 0.0, speed))

    def set_goal(self, ids: np.ndarray, angle, speed) -> None:
        """Give envs ids a new target (world yaw, m/s) and open a new success segment."""
        self.angle[ids] = angle
        self.direction[ids] = np.stack((np.cos(self.angle[ids]), np.sin(self.angle[ids])), axis=-1)
        self.speed[ids] = speed
        self.tracker.start(ids, SEGMENT_STEPS)
        self.tracker_1s.start(ids, SEGMENT_STEPS)

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        self._draw_goals(env_ids, first=True)
        self.prev_root[env_ids] = ctx.root[env_ids, :2]
        self.speed_error[env_ids] = 0.0
        self.speed_error_1s[env_ids] = 0.0
        self.recent_velocity[env_ids] = 0.0
        for flags in self.result_1s:  # no window closes at a reset
            flags[env_ids] = False

    def _on_goal_change(self, ids: np.ndarray) -> None:
        self._draw_goals(ids, first=False)

    # --------------------------------------------------------- per step
    def after_step(self, ctx: StepContext) -> None:
        velocity = (ctx.root[:, :2] - self.prev_root) / self.dt
        self.prev_root = ctx.root[:, :2].copy()
        self.direction_reward, self.speed_error = direction_reward(velocity, self.direction, self.speed)
        self.recent_velocity = np.roll(self.recent_velocity, -1, axis=1)
        self.recent_velocity[:, -1] = velocity
        _, self.speed_error_1s = direction_reward(self.recent_velocity.mean(1), self.direction, self.speed)

    def reward(self, ctx: StepContext) -> np.ndarray:
        return self.direction_reward

    def success_condition(self, ctx: StepContext) -> np.ndarray:
        return np.abs(self.speed_error) <= SPEED_TOLERANCE

    def success_condition_1s(self, ctx: StepContext) -> np.ndarray:
        return np.abs(self.speed_error_1s) <= SPEED_TOLERANCE

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        success, valid, change = self.tracker.advance(self.success_condition(ctx), ended)
        self.result_1s = self.tracker_1s.advance(self.success_condition_1s(ctx), ended)[:2]
        if change.size:
            self._on_goal_change(change)
        return success, valid

    def prior(self, ctx: PriorState) -> Prior:
        """The pelvis walks toward the target direction at the target speed, turning to it at TURN_RATE:
        near token t+10 (pelvis translation and rotation, root velocity) and the far token at t+1 s
        (pelvis translation)."""
        frames = walking_frames(ctx, as_float64(self.direction), as_float64(self.speed), as_float64(self.angle), self.dt,
                                {PELVIS: PELVIS_WALK_HEIGHT})
        slots = jc_slots()
        frames.slots[:] = slots
        frames.visible[:] = slots.flatten(1).any(-1)
        return Prior(frames)

    def markers(self, env_id: int) -> list:
        start = self.env.sim.xpos[env_id, 1] * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.05]
        direction = [*self.direction[env_id], 0.0]
        return [arrow(start, direction, 0.3 * float(self.speed[env_id]), (0.1, 0.9, 0.2, 1))]

    def goal(self, ctx: StepContext) -> np.ndarray:
        return np.concatenate((ctx.to_heading_frame(self.direction), self.speed[:, None]), axis=-1)

    def observe(self, ctx: StepContext) -> dict:
        return {
            keys.TASK_GOAL: self.goal(ctx).astype(np.float32),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: np.abs(self.speed_error).astype(np.float32)[:, None],
            keys.SUCCESS_1S: self.result_1s[0][:, None],
            keys.SUCCESS_1S_VALID: self.result_1s[1][:, None],
        }
