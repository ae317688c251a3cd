"""Pieces every goal-reaching task uses: heading-frame goals and the body entry the encoder reads."""

from __future__ import annotations

import math

import torch
from torchrl.data import Composite, Unbounded

from tasktokens import keys
from tasktokens.envs.tasks.base import StepContext

TASK_BODY_POS = (keys.TASK, "body_pos")


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def uniform(n: int, low: float, high: float, generator: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(n, generator=generator, dtype=torch.float64)


def head_and_pelvis(ctx: StepContext, head: int) -> torch.Tensor:
    """(N, 6): pelvis and head positions relative to the root's ground point, heading frame.

    Egocentric, so the task encoder sees the same numbers wherever the humanoid stands (SPEC
    fix: the reference code fed world-frame positions).
    """
    pos = ctx.bodies.pos[:, [0, head]]
    rel = torch.cat((pos[..., :2] - pos[:, :1, :2], pos[..., 2:]), dim=-1)
    return ctx.to_heading_frame(rel).reshape(-1, 6).float()


def task_spec(num_envs: int, goal_size: int) -> Composite:
    """Spec of ("task", "goal"), ("task", "body_pos") and the task's error entry."""
    n = num_envs
    return Composite(
        {
            keys.TASK: Composite(goal=Unbounded((n, goal_size)), body_pos=Unbounded((n, 6)), shape=(n,)),
            keys.TASK_ERROR: Unbounded((n, 1)),
        },
        shape=(n,),
    )
