"""Upright: the trivial task that rewards standing, so the bare env is usable and testable."""

from __future__ import annotations

import numpy as np

from tasktokens.envs.tasks.base import StepContext, Task


class UprightTask(Task):
    """Reward = how vertical the root's z axis is (its world-z component, floored at 0)."""

    name = "upright"

    def reward(self, ctx: StepContext) -> np.ndarray:
        return np.maximum(ctx.bodies.rot[:, 0, 2, 2], 0.0)
