"""Long Jump: run 20 m down a 1 m corridor and jump as far as possible past the take-off line.

The humanoid starts at the origin facing +x; the line is at x = 20 m and the goal point at x = 30 m
(a marker geom shows the line; the corridor is a termination rule, |root y| <= 0.5 m). Goal (4):
goal - root in the heading frame (3) and line x - root x (1).

Reward: progress toward the goal over the step (clamped to [0, 1] m) + 0.01 root x velocity +
0.1 root height once a foot is past the line + 30 x jump length at landing. Landing is the first
step with a foot past the line while a foot touches the floor; the jump length is then the mean x
of all bodies minus the line's x. The episode ends at landing, on leaving the corridor, or on a
fall. Success (one window per episode): the jump is longer than 1.5 m.
"""

from __future__ import annotations

import mujoco
import numpy as np
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.assets.humanoid import FOOT_BODIES, FOOT_GEOMS
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, WALK_STARTS, head_and_pelvis, task_spec

LINE_X = 20.0
GOAL_X = 30.0
CORRIDOR_HALF_WIDTH = 0.5
CONTACT_HEIGHT = 0.01  # a foot box corner this close to the floor touches it
SUCCESS_LENGTH = 1.5


class LongJumpTask(Task):
    name = "long_jump"
    start_clips = WALK_STARTS
    goal_text = "run 20 m down a 1 m corridor and jump past the take-off line"
    success_text = "a jump longer than 1.5 m past the line"
    faces_forward = True

    def edit_scene(self, spec: mujoco.MjSpec) -> None:
        """A visual take-off line and corridor edges (no collisions)."""
        marks = (("take_off_line", [LINE_X, 0, 0.002], [0.03, CORRIDOR_HALF_WIDTH, 0.002], [0.9, 0.1, 0.1, 1]),
                 ("corridor_left", [LINE_X / 2, CORRIDOR_HALF_WIDTH, 0.002], [LINE_X / 2 + 5, 0.01, 0.002], [1, 1, 1, 1]),
                 ("corridor_right", [LINE_X / 2, -CORRIDOR_HALF_WIDTH, 0.002], [LINE_X / 2 + 5, 0.01, 0.002], [1, 1, 1, 1]))
        for name, pos, size, rgba in marks:
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, rgba=rgba,
                                    contype=0, conaffinity=0)

    def bind(self, env) -> None:
        super().bind(env)
        n = self.num_envs
        self.head = env.body_index("head")
        self.feet = [env.body_index(b) for b in FOOT_BODIES]
        self.foot_geoms = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FOOT_GEOMS]
        self.sim = env.sim
        self.dt = env.control_dt
        self.prev_distance = np.zeros(n)
        self.jump_length = np.zeros(n)
        self.landed = np.zeros(n, dtype=bool)
        self.left_corridor = np.zeros(n, dtype=bool)

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, 4)

    def _distance(self, ctx: StepContext) -> np.ndarray:
        return np.hypot(GOAL_X - ctx.root[:, 0], ctx.root[:, 1])

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        self.prev_distance[env_ids] = self._distance(ctx)[env_ids]
        self.jump_length[env_ids] = 0.0
        self.landed[env_ids] = False

    def after_step(self, ctx: StepContext) -> None:
        pos = ctx.bodies.pos
        distance = self._distance(ctx)
        self.progress = np.clip(self.prev_distance - distance, 0.0, 1.0)
        self.prev_distance = distance
        self.past_line = (pos[:, self.feet, 0] > LINE_X).any(-1)
        touching = self.sim.lowest_box_corner(self.foot_geoms) < CONTACT_HEIGHT
        self.landing = self.past_line & touching & ~self.landed
        self.jump_length = np.where(self.landing, pos[:, :, 0].mean(-1) - LINE_X, self.jump_length)
        self.landed |= self.landing
        self.left_corridor = np.abs(ctx.root[:, 1]) > CORRIDOR_HALF_WIDTH

    def reward(self, ctx: StepContext) -> np.ndarray:
        reward = self.progress + 0.01 * ctx.bodies.lin_vel[:, 0, 0] + 0.1 * ctx.root[:, 2] * self.past_line
        return reward + 30.0 * self.jump_length * self.landing

    def terminated(self, ctx: StepContext) -> np.ndarray:
        return self.landed | self.left_corridor

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ended & self.landed & (self.jump_length > SUCCESS_LENGTH), ended

    def observe(self, ctx: StepContext) -> dict:
        root = ctx.root
        to_goal = np.stack((GOAL_X - root[:, 0], -root[:, 1], -root[:, 2]), -1)
        goal = np.concatenate((ctx.to_heading_frame(to_goal), (LINE_X - root[:, 0])[:, None]), -1)
        return {
            keys.TASK_GOAL: goal.astype(np.float32),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.jump_length.astype(np.float32)[:, None],
        }
