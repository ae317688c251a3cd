"""Pieces every goal-reaching task uses: heading-frame goals and the body entry the encoder reads."""

from __future__ import annotations

import math

import numpy as np
from torchrl.data import Composite, Unbounded

from tasktokens import keys
from tasktokens.envs.tasks.base import StepContext

TASK_BODY_POS = keys.TASK_BODY_POS


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    return np.remainder(angle + math.pi, 2 * math.pi) - math.pi


def head_and_pelvis(ctx: StepContext, head: int) -> np.ndarray:
    """(N, 6): pelvis and head positions relative to the root's ground point, heading frame.

    Egocentric, so the task encoder sees the same numbers wherever the humanoid stands (SPEC
    fix: the reference code fed world-frame positions).
    """
    rel = ctx.bodies.pos[:, [0, head]].copy()
    rel[..., :2] -= ctx.bodies.pos[:, None, 0, :2]
    return ctx.to_heading_frame(rel).reshape(-1, 6).astype(np.float32)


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


# Where every task episode starts (SPEC section 4): a frame of a walk or turn clip (and their
# mirrors), never a jump, kick, punch or spin frame, which is a fall the BFM cannot avoid. The
# reference starts standing; our BFM cannot start from a stand yet.
WALK_STARTS = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")

