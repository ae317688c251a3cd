"""Strike: knock over a standing box (SPEC section 4).

The box is 0.4 x 0.4 x 1.8 m and 8.6 kg, free to topple, placed at each reset U(0.5, 10) m away
(U(0.5, 1.5) m with probability 0.5, drawn per env) in a uniform direction around the root, upright
with a random yaw. Goal (15), heading frame: box position relative to the root with z the box's
absolute height (3), box rotation as tan-norm (6), box linear and angular velocity (3 + 3).

Reward 0.6 clamp(1 - up . up0, 0) + 0.4 exp(-4 clamp(1 - u, 0)^2), u the root's planar speed
toward the box (the speed term is 0 when u <= 0); 1 once the box is down (its up axis more than
~78 degrees from vertical, up . up0 < 0.2). The episode ends on a fall (in evaluation too: a
humanoid collapsing onto the box is no strike) or when the box is touched by a body that may not
strike (anything but the right hand and forearm and the feet). Success (one window per episode):
the box is down at the episode's end and the humanoid is on its feet.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch
from torchrl.data import Composite

from tasktokens import keys
from tasktokens.envs.rotations import quat_to_matrix
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.common import TASK_BODY_POS, head_and_pelvis, task_spec, uniform

BOX = "strike_target"
BOX_HALF_SIZE = (0.2, 0.2, 0.9)
BOX_MASS = 8.6
FAR, NEAR = (0.5, 10.0), (0.5, 1.5)
NEAR_PROB = 0.5
DOWN_COS = 0.2
STRIKE_BODIES = ("right_hand", "right_lower_arm", "right_foot", "left_foot")


class StrikeTask(Task):
    name = "strike"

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
        self.up_cos = torch.ones(self.num_envs, dtype=torch.float64)
        self.fallen = torch.zeros(self.num_envs, dtype=torch.bool)

    def observation_spec(self) -> Composite:
        return task_spec(self.num_envs, 15)

    def focus(self, env_id: int) -> list:
        return [self.sim.xpos[env_id, self.box_body]]

    def reset(self, env_ids: torch.Tensor, ctx: StepContext) -> None:
        n, g = len(env_ids), self.generator
        near = torch.rand(n, generator=g) < NEAR_PROB
        distance = torch.where(near, uniform(n, *NEAR, g), uniform(n, *FAR, g))
        angle = uniform(n, -math.pi, math.pi, g)
        yaw = uniform(n, -math.pi, math.pi, g)
        root = ctx.bodies.pos[env_ids, 0]
        pose = torch.stack(
            (root[:, 0] + distance * torch.cos(angle), root[:, 1] + distance * torch.sin(angle),
             torch.full((n,), BOX_HALF_SIZE[2], dtype=torch.float64),
             torch.cos(yaw / 2), torch.zeros(n, dtype=torch.float64), torch.zeros(n, dtype=torch.float64),
             torch.sin(yaw / 2)), -1)
        ids = env_ids.numpy()
        self.sim.qpos[ids, self.qpos_adr : self.qpos_adr + 7] = pose.numpy()
        self.sim.qvel[ids, self.qvel_adr : self.qvel_adr + 6] = 0.0
        self.sim.forward(ids)
        self.up_cos[env_ids] = 1.0

    def _box(self) -> tuple[torch.Tensor, torch.Tensor]:
        pos = torch.from_numpy(self.sim.xpos[:, self.box_body])
        rot = quat_to_matrix(torch.from_numpy(self.sim.xquat[:, self.box_body]))
        return pos, rot

    def reward(self, ctx: StepContext) -> torch.Tensor:
        box_pos, box_rot = self._box()
        self.up_cos = box_rot[:, 2, 2]
        to_box = box_pos[:, :2] - ctx.bodies.pos[:, 0, :2]
        toward = to_box / to_box.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        u = (ctx.bodies.lin_vel[:, 0, :2] * toward).sum(-1)
        approach = torch.where(u > 0, torch.exp(-4 * (1 - u).clamp_min(0) ** 2), torch.zeros_like(u))
        reward = 0.6 * (1 - self.up_cos).clamp_min(0) + 0.4 * approach
        return torch.where(self.up_cos < DOWN_COS, torch.ones_like(reward), reward).float()

    def terminated(self, ctx: StepContext) -> torch.Tensor:
        self.fallen = torch.from_numpy(self.env.fallen()[:, 0])
        return self.fallen | torch.from_numpy((self.sim.sensordata[:, self._forbidden_adr] > 0).any(axis=1))

    def update(self, ctx: StepContext, ended: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return ended & (self.up_cos < DOWN_COS) & ~self.fallen, ended

    def observe(self, ctx: StepContext) -> dict:
        box_pos, box_rot = self._box()
        rel = torch.cat((box_pos[:, :2] - ctx.bodies.pos[:, 0, :2], box_pos[:, 2:]), -1)
        axes = torch.stack((box_rot[..., 0], box_rot[..., 2]), 1)  # box x and z axes, world
        qvel = torch.from_numpy(self.sim.qvel[:, self.qvel_adr : self.qvel_adr + 6])
        ang_world = (box_rot @ qvel[:, 3:].unsqueeze(-1)).squeeze(-1)  # free joints: local angular velocity
        vectors = torch.stack((rel, axes[:, 0], axes[:, 1], qvel[:, :3], ang_world), 1)
        return {
            keys.TASK_GOAL: ctx.to_heading_frame(vectors).reshape(-1, 15).float(),
            TASK_BODY_POS: head_and_pelvis(ctx, self.head),
            keys.TASK_ERROR: self.up_cos.float().unsqueeze(-1),
        }
