"""The task interface: what a task adds to HumanoidEnv (goal, reward, termination, success).

HumanoidEnv owns the physics, resets, falls and the state observation; a task is a small object
with hooks, in the manner of dm_control's composer.Task. Every hook is batched over the envs:
arrays are (N, ...) and no hook loops over envs in Python. Hooks work on numpy arrays, like the
env's own hot path (on these small arrays a numpy op costs a few microseconds, a torch op 5-15,
and the hooks run every control step); the env turns what they return into tensors once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import torch
from torchrl.data import Composite

from tasktokens.envs.priors import Prior, PriorState
from tasktokens.envs.sim import BodyState
from tasktokens.envs.text import WALK_UPRIGHT

if TYPE_CHECKING:
    from tasktokens.envs.humanoid import HumanoidEnv


@dataclass
class StepContext:
    """What a task sees after a physics step (or after a reset); numpy views, float64."""

    bodies: BodyState  # world-frame body kinematics, (N, bodies, ...)
    root: np.ndarray  # the root body's position, (N, 3)
    heading: np.ndarray  # root yaw, (N,)
    fallen: np.ndarray  # (N,) bool: a body other than the feet is below the env's fall height
    qpos: np.ndarray  # (N, nq)
    qvel: np.ndarray  # (N, nv)
    action: np.ndarray | None  # the applied action in [-1, 1], (N, nu); None at reset
    episode_step: np.ndarray  # control steps since each env's episode began, (N,)
    _turn: tuple[np.ndarray, np.ndarray] | None = None

    def to_heading_frame(self, vectors: np.ndarray) -> np.ndarray:
        """World-frame vectors (N, ..., 2 or 3) turned into each env's heading frame (yaw removed)."""
        if self._turn is None:
            self._turn = (np.cos(self.heading), np.sin(self.heading))
        c, s = (a.reshape(-1, *([1] * (vectors.ndim - 2))) for a in self._turn)
        out = vectors.copy()
        x, y = vectors[..., 0], vectors[..., 1]
        out[..., 0] = c * x + s * y
        out[..., 1] = c * y - s * x
        return out


class Task:
    """Base class: a task with no goal, no reward and no termination of its own.

    Subclasses override what they need. `bind` is called once by the env, before any reset. Per
    step the env calls after_step, then reward, terminated, truncated, update, and observe (and
    the prior) on the same StepContext.
    """

    name = "none"
    faces_forward = False  # episodes start facing +x (the env's random heading is not applied)
    # Clips whose frames start the episodes of a "motion" reset (None: any clip of the library).
    start_clips: tuple[str, ...] | None = None
    default_prompt = WALK_UPRIGHT  # the text token's prompt under a "text" priors mode

    def edit_scene(self, spec: mujoco.MjSpec) -> None:
        """Add task bodies (boxes, markers) to the humanoid's scene before it is compiled."""

    def bind(self, env: "HumanoidEnv") -> None:
        """Attach to the env: its size, device, random generator and simulations."""
        self.env = env
        self.num_envs = env.num_envs
        self.device = env.device
        self.generator = env.rng

    def rand(self, n: int) -> np.ndarray:
        """n uniform draws in [0, 1) from the env's seeded generator."""
        return torch.rand(n, generator=self.generator, dtype=torch.float64).numpy()

    def uniform(self, n: int, low: float, high: float) -> np.ndarray:
        return low + (high - low) * self.rand(n)

    def observation_spec(self) -> Composite:
        """Spec of the entries `observe` writes (batch dims included)."""
        return Composite(shape=(self.num_envs,))

    def initial_states(self, env_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(qpos, qvel) of the humanoid to start envs env_ids from, world frame, or None to let the
        env draw them (standing pose or a MotionLibrary frame, at the origin, random heading)."""
        return None

    def reset(self, env_ids: np.ndarray, ctx: StepContext) -> None:
        """Start new episodes in envs env_ids (sample goals)."""

    def after_step(self, ctx: StepContext) -> None:
        """Compute the step's quantities once (speeds, errors, the box's tilt, a landing), right
        after the physics step: reward, terminated, update, observe and prior only read them, so
        no hook depends on another having run first (dm_control's after_step)."""

    def observe(self, ctx: StepContext) -> dict:
        """Task entries of the observation (numpy, float32), keyed as in observation_spec."""
        return {}

    def reward(self, ctx: StepContext) -> np.ndarray:
        """(N,) reward of the step that led to ctx, from the quantities after_step computed."""
        return np.zeros(self.num_envs)

    def terminated(self, ctx: StepContext) -> np.ndarray:
        """(N,) bool: task-specific termination (falls are the env's, in training)."""
        return np.zeros(self.num_envs, dtype=bool)

    def truncated(self, ctx: StepContext) -> np.ndarray:
        """(N,) bool: the task's own time limit (a reference clip that ends), beside the env's."""
        return np.zeros(self.num_envs, dtype=bool)

    def state_dict(self) -> dict:
        """What the task has learnt from past episodes (Tracking's per-clip failure rates), for a
        resumed training run to carry on with; none by default. It travels in its HumanoidEnv's
        state_dict (checkpoints.env_state_dict also reaches it under a TransformedEnv)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        if state:
            raise ValueError(f"the {self.name} task keeps no state, got {sorted(state)}")

    def prior(self, ctx: PriorState) -> Prior | None:
        """The task's hand-made joint-conditioning prior (J.C.) for the current state: sparse
        future targets (and optionally text); None: every target hidden."""
        return None

    def markers(self, env_id: int) -> list:
        """Targets to draw when rendering env env_id: tasktokens.envs.markers tuples."""
        return []

    def focus(self, env_id: int) -> list:
        """World points (besides the humanoid) a rendering camera should keep in view."""
        return []

    def update(self, ctx: StepContext, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After the step's reward: book success, move the goal schedule on.

        `ended` (N,) bool marks episodes that end at this step. Returns (success, valid), (N,)
        bool: the results of the success windows that closed at this step.
        """
        none = np.zeros(self.num_envs, dtype=bool)
        return none, none
