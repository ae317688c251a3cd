"""The tasks as gymnasium environments, for users outside TorchRL.

Importing this module registers `tasktokens/<Task>-v0` for every trainable task, with a single-env
entry point and a vector entry point (the batched MuJoCo env itself, not copies of one env):

    import gymnasium
    import tasktokens.envs.gymnasium_env  # noqa: F401  (registers the ids)
    envs = gymnasium.make_vec("tasktokens/Direction-v0", num_envs=64, priors="jc")
    env = gymnasium.make("tasktokens/Reach-v0")

Observations are dicts of float32 arrays: the 223-d state ("observation"), the task goal and the
pelvis/head positions the task encoder reads ("goal", "body_pos"), and with priors the prior
tokens' inputs ("targets", "target_slots", "target_mask", "text", "text_mask"; bools as 0/1).
Actions are in [-1, 1] per actuator, through the humanoid's `actuation` (a keyword of both entry
points; the one a policy was trained on). The vector env resets a finished sub-env in the same step
(gymnasium's SAME_STEP autoreset): that step returns the new episode's first observation and
puts the last one in info["final_obs"].
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from tasktokens import keys
from tasktokens.envs.factory import make_env
from tasktokens.envs.priors import TARGET_MASK, TARGET_SLOTS, TARGETS, TEXT, TEXT_MASK
from tasktokens.names import DEFAULT_ACTUATION, TRAINABLE_TASKS

OBSERVED = {"observation": keys.OBSERVATION, "goal": keys.TASK_GOAL, "body_pos": keys.TASK_BODY_POS}
PRIORS = {"targets": TARGETS, "target_slots": TARGET_SLOTS, "target_mask": TARGET_MASK, "text": TEXT,
          "text_mask": TEXT_MASK}


def _gym_id(task: str) -> str:
    return "tasktokens/" + "".join(part.capitalize() for part in task.split("_")) + "-v0"


class _Batched:
    """The torchrl env behind both gymnasium classes, and the conversion of its TensorDicts."""

    def __init__(self, task: str, num_envs: int, priors: str, eval: bool, seed: int | None, actuation: str) -> None:
        self.env = make_env(task, num_envs, seed=seed, priors=priors, eval=eval, actuation=actuation)
        self.entries = {**OBSERVED, **(PRIORS if priors != "none" else {})}
        specs = self.env.observation_spec
        self.shapes = {name: tuple(specs[key].shape[1:]) for name, key in self.entries.items()}
        self.td = None

    def observation(self, td) -> dict[str, np.ndarray]:
        return {name: td[key].to(torch.float32).numpy() for name, key in self.entries.items()}

    def space(self, batch: tuple[int, ...]) -> spaces.Dict:
        return spaces.Dict({name: spaces.Box(-np.inf, np.inf, batch + shape, np.float32)
                            for name, shape in self.shapes.items()})

    def reset(self, seed: int | None):
        if seed is not None:
            self.env.set_seed(seed)
        self.td = self.env.reset()
        return self.observation(self.td)

    def step(self, actions: np.ndarray):
        action = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(self.env.batch_size[0], -1)
        out, self.td = self.env.step_and_maybe_reset(self.td.set(keys.ACTION, action))
        nxt = out["next"]
        flat = lambda key: nxt[key].reshape(-1).numpy()  # noqa: E731
        return (self.observation(nxt), flat(keys.REWARD).astype(np.float64), flat(keys.TERMINATED),
                flat(keys.TRUNCATED), nxt)


class HumanoidVectorEnv(VectorEnv):
    """A task's batched MuJoCo env as a gymnasium VectorEnv (SAME_STEP autoreset)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, task: str = "direction", num_envs: int = 1, priors: str = "none", eval: bool = False,
                 seed: int | None = None, actuation: str = DEFAULT_ACTUATION) -> None:
        self.batched = _Batched(task, num_envs, priors, eval, seed, actuation)
        self.num_envs = num_envs
        self.single_observation_space = self.batched.space(())
        self.observation_space = self.batched.space((num_envs,))
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.batched.env.action_spec.shape[-1],), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (num_envs, self.single_action_space.shape[0]), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.batched.reset(seed), {}

    def step(self, actions):
        observation, reward, terminated, truncated, nxt = self.batched.step(actions)
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():  # the returned observation is the new episode's first; the last one is here
            info = {"final_obs": observation, "_final_obs": done}
            observation = self.batched.observation(self.batched.td)
        return observation, reward, terminated, truncated, info

    def close_extras(self, **kwargs) -> None:
        self.batched.env.close()


class HumanoidGymEnv(gymnasium.Env):
    """One env of a task as a gymnasium Env."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "direction", priors: str = "none", eval: bool = False,
                 actuation: str = DEFAULT_ACTUATION) -> None:
        self.batched = _Batched(task, 1, priors, eval, None, actuation)
        self.observation_space = self.batched.space(())
        self.action_space = spaces.Box(-1.0, 1.0, (self.batched.env.action_spec.shape[-1],), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._one(self.batched.reset(seed)), {}

    def step(self, action):
        observation, reward, terminated, truncated, _ = self.batched.step(action)
        return self._one(observation), float(reward[0]), bool(terminated[0]), bool(truncated[0]), {}

    @staticmethod
    def _one(observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {name: value[0] for name, value in observation.items()}

    def close(self) -> None:
        self.batched.env.close()


for _task in TRAINABLE_TASKS:
    if _gym_id(_task) not in gymnasium.registry:
        gymnasium.register(id=_gym_id(_task), entry_point=HumanoidGymEnv, vector_entry_point=HumanoidVectorEnv,
                           kwargs={"task": _task})
