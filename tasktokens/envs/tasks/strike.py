"""Strike: knock over a standing box (SPEC section 4).

The box is 0.4 x 0.4 x 1.8 m and 8.6 kg, free to topple, placed at each reset U(0.5, 10) m away
(U(0.5, 1.5) m with probability 0.5, drawn per env) in a uniform direction around the root, upright
with a random yaw. Goal (15), heading frame: box position relative to the root with z the box's
absolute height (3), box rotation as tan-norm (6), box linear and angular velocity (3 + 3).

Reward 0.6 clamp(1 - up . up0, 0) + 0.4 exp(-4 clamp(1 - u, 0)^2), u the root's planar speed
toward the box (the speed term is 0 when u <= 0); 1 once the box is down (its up axis more than
~78 degrees from vertical, up . up0 < 0.2). The episode ends on a fall (in evaluation too: a
humanoid collapsing onto the box is no strike) or when the box is touched by a body that may not
strike (anything but the right hand and forearm and the feet), and, with the env's
success_termination (evaluation), when the box is down. Success (one window per episode): the box
is down at the episode's end (SPEC; the reference's rule with its success termination at
evaluation). A fall after the strike therefore ends a training episode as a success, and an
evaluation episode ends at the strike.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.envs.priors import (
    HEAD,
    HEAD_WALK_HEIGHT,
    NEAR_STEPS,
    PELVIS,
    PELVIS_WALK_HEIGHT,
    ROOT,
    ROTATION,
    TRANSLATION,
    Prior,
    PriorState,
    as_float64,
    walking_frames,
)
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, WALK_STARTS, head_and_pelvis, task_spec

BOX = "strike_target"
BOX_HALF_SIZE = (0.2, 0.2, 0.9)
BOX_MASS = 8.6
FAR, NEAR = (0.5, 10.0), (0.5, 1.5)
NEAR_PROB = 0.5
DOWN_COS = 0.2
STRIKE_BODIES = ("right_hand", "right_lower_arm", "right_foot", "left_foot")

STRIKE_APPROACH_SPEED = 1.0  # m/s, the Strike prior's walk toward the box
STRIKE_NEAR = 2.0  # m: closer than this the Strike prior hides every token (the task token strikes)


class StrikeTask(Task):
    name = "strike"
    start_clips = WALK_STARTS
    goal_text = "walk to a standing 0.4 x 0.4 x 1.8 m box 0.5-10 m away and knock it over"
    success_text = "the box down (its up axis > 78 deg from vertical) at the episode's end"

    def edit_scene(self, spec: mujoco.MjSpec) -> None:
        """The box, and a contact sensor between it and each humanoid body."""
        humanoid = [b.name for b in spec.bodies if b.name and b.name != "world"]
        box = spec.worldbody.add_body(name=BOX, pos=[2.0, 0.0, BOX_HALF_SIZE[2]])
        box.add_freejoint(name=BOX)
        box.add_geom(name=BOX, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOX_HALF_SIZE), mass=BOX_MASS,
                     rgba=[0.3, 0.5, 0.9, 1])
        for body in humanoid:
            spec.add_sensor(name=f"{BOX}_touches_{body}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_BODY, objname=BOX, reftype=mujoco.mjtObj.mjOBJ_BODY,
                            refname=body, intprm=[1, 0, 1])  # data: found; no reduction; 1 contact

    def bind(self, env) -> None:
        super().bind(env)
        model = env.model
        self.sim = env.sim
        self.head = env.body_index("head")
        self.box_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOX)
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, BOX)
        self.qpos_adr, self.qvel_adr = int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
        names = env.body_names
        adr = [int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"{BOX}_touches_{b}")])
               for b in names]
        forbidden = [a for a, b in zip(adr, names) if b not in STRIKE_BODIES]
        self._forbidden_adr = np.array(forbidden)
        self.up_cos = np.ones(self.num_envs)
        self._box_rot = self.sim.batch.bind("xmat").reshape(self.num_envs, -1, 3, 3)[:, self.box_body]

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, 15)

    def focus(self, env_id: int) -> list:
        return [self.box_position()[env_id]]

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        n = len(env_ids)
        near = self.rand(n) < NEAR_PROB
        distance = np.where(near, self.uniform(n, *NEAR), self.uniform(n, *FAR))
        angle, yaw = self.uniform(n, -math.pi, math.pi), self.uniform(n, -math.pi, math.pi)
        root = ctx.root[env_ids]
        pose = np.stack((root[:, 0] + distance * np.cos(angle), root[:, 1] + distance * np.sin(angle),
                         np.full(n, BOX_HALF_SIZE[2]), np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)), -1)
        self.sim.qpos[env_ids, self.qpos_adr : self.qpos_adr + 7] = pose
        self.sim.qvel[env_ids, self.qvel_adr : self.qvel_adr + 6] = 0.0
        self.sim.forward(env_ids)
        self.up_cos[env_ids] = 1.0

    def box_position(self) -> np.ndarray:
        return self.sim.xpos[:, self.box_body]

    def after_step(self, ctx: StepContext) -> None:
        self.up_cos = self._box_rot[:, 2, 2].copy()
        to_box = self.box_position()[:, :2] - ctx.root[:, :2]
        toward = to_box / np.maximum(np.linalg.norm(to_box, axis=-1, keepdims=True), 1e-6)
        u = (ctx.bodies.lin_vel[:, 0, :2] * toward).sum(-1)
        self.approach = np.where(u > 0, np.exp(-4 * np.maximum(1 - u, 0) ** 2), 0.0)
        self.hit = (self.sim.sensordata[:, self._forbidden_adr] > 0).any(axis=1)  # by a non-strike body

    def reward(self, ctx: StepContext) -> np.ndarray:
        reward = 0.6 * np.maximum(1 - self.up_cos, 0) + 0.4 * self.approach
        return np.where(self.box_down(), 1.0, reward)

    def box_down(self) -> np.ndarray:
        """(N,) bool: the box's up axis is more than ~78 degrees from vertical, as of this step's after_step()."""
        return self.up_cos < DOWN_COS

    def terminated(self, ctx: StepContext) -> np.ndarray:
        ends = ctx.fallen | self.hit
        return ends | self.box_down() if self.env.success_termination else ends

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ended & self.box_down(), ended

    def prior(self, ctx: PriorState) -> Prior:
        """The Strike finite-state machine, per env, as the reference code runs it (SPEC section 4):
        (A) 2 m or farther from the box, walk at it, turning to face it at TURN_RATE (t+10 and far
        tokens: pelvis and head, root velocity); (B) closer, every prior token hidden, the task token
        alone drives the strike; (C) once the box is down, nothing. Text is off in every phase."""
        box = as_float64(self.box_position()[:, :2])
        to_box = box - ctx.bodies.pos[:, 0, :2]
        distance = to_box.norm(dim=-1)
        direction = to_box / distance.clamp_min(1e-6).unsqueeze(-1)
        facing = torch.atan2(direction[:, 1], direction[:, 0])
        speed = torch.full_like(distance, STRIKE_APPROACH_SPEED)
        frames = walking_frames(ctx, direction, speed, facing, self.env.control_dt,
                                {PELVIS: PELVIS_WALK_HEIGHT, HEAD: HEAD_WALK_HEIGHT})
        down = torch.from_numpy(self.box_down())
        approach = (distance >= STRIKE_NEAR) & ~down
        frames.visible[:, [NEAR_STEPS - 1, NEAR_STEPS]] = approach.unsqueeze(-1)
        frames.slots[:, NEAR_STEPS - 1, PELVIS] = True
        frames.slots[:, NEAR_STEPS - 1, HEAD] = True
        frames.slots[:, NEAR_STEPS - 1, ROOT, TRANSLATION] = True
        frames.slots[:, NEAR_STEPS, PELVIS, ROTATION] = True
        frames.slots[:, NEAR_STEPS, HEAD, ROTATION] = True
        return Prior(frames, text_off=True)

    def observe(self, ctx: StepContext) -> dict:
        box_pos, box_rot = self.box_position(), self._box_rot
        rel = np.concatenate((box_pos[:, :2] - ctx.root[:, :2], box_pos[:, 2:]), -1)
        qvel = self.sim.qvel[:, self.qvel_adr : self.qvel_adr + 6]
        ang_world = np.einsum("nij,nj->ni", box_rot, qvel[:, 3:])  # free joints: local angular velocity
        vectors = np.stack((rel, box_rot[..., 0], box_rot[..., 2], qvel[:, :3], ang_world), 1)
        return {
            keys.TASK_GOAL: ctx.to_heading_frame(vectors).reshape(-1, 15).astype(np.float32),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.up_cos.astype(np.float32)[:, None],
        }
